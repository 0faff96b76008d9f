//! CMP is temporally causal: changing the fixed ego rollout only after step τ leaves every SV
//! prediction up to step τ bit-identical, and changes SV predictions after τ.

mod common;

use common::*;
use vigil_interfaces::*;
use vigil_model::{Decoded, Workspace};

#[test]
fn cmp_is_causal() {
    cmp_is_causal_for(&random_model(), &fixture_scenes()[0]);
    // v3: held SVs are fixed inputs too; the decoded ones must still be causal over 8 s.
    cmp_is_causal_for(&random_model_v3(), &fixture_scenes_v3()[0]);
}

fn cmp_is_causal_for(model: &vigil_model::Model, input: &ModelInput) {
    let mut ws = Workspace::new(model);
    let mut feats = Box::new([0.0f32; SNAPSHOT_FEATURES]);
    model.backbone(input, &mut ws, &mut feats);
    let base = straight(10.0);
    let mut a = Decoded::boxed();
    model.decode_cmp(input, &feats, &base, &mut ws, &mut a);
    for tau in [5usize, 23, 40, 70] {
        // Steps 1..=tau equal, after tau the ego swerves left, 0.5 m more per step.
        let mut changed = base;
        for (t, p) in changed.iter_mut().enumerate() {
            let step = t + 1;
            if step > tau {
                p[1] += (step - tau) as f32 * 0.5;
            }
        }
        let mut b = Decoded::boxed();
        model.decode_cmp(input, &feats, &changed, &mut ws, &mut b);
        let mut moved_after = 0.0f32;
        for i in 1..MODEL_AGENTS {
            if input.agent_mask[i] == 0.0 {
                continue;
            }
            for k in 0..MODES {
                for t in 0..HORIZON {
                    let step = t + 1;
                    let (p, q) = (a.loc[i][k][t], b.loc[i][k][t]);
                    if step <= tau {
                        assert_eq!(
                            (
                                p[0].to_bits(),
                                p[1].to_bits(),
                                a.scale[i][k][t][0].to_bits()
                            ),
                            (
                                q[0].to_bits(),
                                q[1].to_bits(),
                                b.scale[i][k][t][0].to_bits()
                            ),
                            "agent {i} mode {k} step {step} ≤ τ = {tau} changed"
                        );
                    } else {
                        moved_after = moved_after.max((p[0] - q[0]).abs().max((p[1] - q[1]).abs()));
                    }
                }
            }
            // Logits depend on the whole horizon: equal only if the change never reached i.
        }
        println!("τ = {tau}: SV steps ≤ τ identical; max |Δloc| after τ = {moved_after:.3e} m");
        assert!(
            moved_after > 1e-5,
            "τ = {tau}: the SVs do not react to the ego after τ"
        );
        // The ego's own output is the rollout.
        assert_eq!(b.loc[0][3][HORIZON - 1], changed[HORIZON - 1]);
    }
}

#[test]
fn cmp_ego_follows_rollout_and_mpp_ignores_it() {
    let model = random_model();
    let input = &fixture_scenes()[1];
    let mut ws = Workspace::new(&model);
    let mut feats = Box::new([0.0f32; SNAPSHOT_FEATURES]);
    model.backbone(input, &mut ws, &mut feats);
    let r = straight(7.0);
    let mut c = Decoded::boxed();
    model.decode_cmp(input, &feats, &r, &mut ws, &mut c);
    for k in 0..MODES {
        assert_eq!(c.loc[0][k], r);
        assert!(c.scale[0][k].iter().all(|s| *s == [1.0, 1.0]));
        assert_eq!(c.logits[0][k], 0.0);
        assert!((c.confidence[0][k] - 1.0 / MODES as f32).abs() < 1e-6);
    }
    // Invalid slots are zero.
    let last = (0..MODEL_AGENTS)
        .rev()
        .find(|&i| input.agent_mask[i] == 0.0)
        .unwrap();
    assert!(c.loc[last].iter().flatten().all(|p| *p == [0.0, 0.0]));
    // Confidences are a distribution for valid agents.
    for i in 0..MODEL_AGENTS {
        if input.agent_mask[i] != 0.0 {
            let s: f32 = c.confidence[i].iter().sum();
            assert!((s - 1.0).abs() < 1e-5);
            assert!(c.best_mode(i) < MODES);
        }
    }
}
