//! The v2 decoder semantics (`MODEL.md` "v2") checked against their definition, independently of
//! the PyTorch fixtures: SVs outside the ego's neighbour list are the constant-velocity line
//! with scale 1 and uniform confidence; a decoded SV's steps after `sv_chunks` continue its last
//! decoded chunk's displacement at the last decoded scale; CMP SV outputs do not depend on the
//! ego plan beyond the SV horizon; `decode_cmp_chunks` equals `decode_cmp` where it decodes.

mod common;

use common::*;
use vigil_interfaces::*;
use vigil_model::{Decoded, Workspace};

fn rot_t(yaw: f32, v: [f32; 2]) -> [f32; 2] {
    let (s, c) = yaw.sin_cos();
    [c * v[0] + s * v[1], -s * v[0] + c * v[1]]
}

#[test]
fn constant_velocity_svs_and_the_tail() {
    let model = random_model_v2();
    let input = &fixture_scenes_v2()[0];
    let mut ws = Workspace::new(&model);
    let mut feats = Box::new([0.0f32; SNAPSHOT_FEATURES]);
    model.backbone(input, &mut ws, &mut feats);
    let mut out = Decoded::boxed();
    let t0 = CHUNK * model.config.sv_chunks;
    for pass in ["mpp", "cmp"] {
        if pass == "mpp" {
            model.decode_mpp(input, &feats, &mut ws, &mut out);
        } else {
            model.decode_cmp(input, &feats, &straight(9.0), &mut ws, &mut out);
        }
        let nbrs: Vec<usize> = input.aa_index[0]
            .iter()
            .filter(|&&j| j > 0)
            .map(|&j| j as usize)
            .collect();
        let mut n_cv = 0;
        for i in 1..MODEL_AGENTS {
            if input.agent_mask[i] == 0.0 {
                continue;
            }
            let v = &input.agent_valid[i];
            let (a, b) = (
                input.agent_xy[i][HISTORY - 1],
                input.agent_xy[i][HISTORY - 2],
            );
            let both = v[HISTORY - 1] * v[HISTORY - 2];
            let d = rot_t(
                input.agent_yaw[i],
                [(a[0] - b[0]) * both, (a[1] - b[1]) * both],
            );
            if !nbrs.contains(&i) {
                n_cv += 1;
                for k in 0..MODES {
                    assert_eq!(out.logits[i][k], 0.0);
                    assert!((out.confidence[i][k] - 1.0 / MODES as f32).abs() < 1e-6);
                    for t in 0..HORIZON {
                        let u = (t + 1) as f32 / CHUNK as f32;
                        let want = [CHUNK as f32 * d[0] * u, CHUNK as f32 * d[1] * u];
                        let got = out.loc[i][k][t];
                        assert!(
                            (got[0] - want[0]).abs() < 1e-4 && (got[1] - want[1]).abs() < 1e-4,
                            "{pass} slot {i} step {}: {got:?} vs {want:?}",
                            t + 1
                        );
                        assert_eq!(out.scale[i][k][t], [1.0, 1.0]);
                    }
                }
            } else {
                // Decoded: the tail continues the last decoded chunk linearly.
                for k in 0..MODES {
                    let l = &out.loc[i][k];
                    let step = [
                        (l[t0 - 1][0] - l[t0 - 6][0]) / 5.0,
                        (l[t0 - 1][1] - l[t0 - 6][1]) / 5.0,
                    ];
                    for t in t0..HORIZON {
                        let n = (t + 1 - t0) as f32;
                        for c in 0..2 {
                            let want = l[t0 - 1][c] + n * step[c];
                            assert!(
                                (l[t][c] - want).abs() < 1e-3 * (1.0 + want.abs()),
                                "{pass} slot {i} mode {k} step {}: {} vs {want}",
                                t + 1,
                                l[t][c]
                            );
                        }
                        assert_eq!(out.scale[i][k][t], out.scale[i][k][t0 - 1]);
                    }
                }
            }
        }
        assert!(
            n_cv > 10,
            "the full scene has SVs outside the ego's neighbours"
        );
    }
}

#[test]
fn cmp_ignores_the_plan_beyond_the_sv_horizon() {
    let model = random_model_v2();
    let input = &fixture_scenes_v2()[0];
    let mut ws = Workspace::new(&model);
    let mut feats = Box::new([0.0f32; SNAPSHOT_FEATURES]);
    model.backbone(input, &mut ws, &mut feats);
    let base = straight(10.0);
    let t0 = CHUNK * model.config.sv_chunks;
    let (mut a, mut b) = (Decoded::boxed(), Decoded::boxed());
    model.decode_cmp(input, &feats, &base, &mut ws, &mut a);
    // The SVs' last decoded chunk sees the ego up to step t0 − 5: a change after it is invisible.
    let mut late = base;
    for p in late.iter_mut().skip(t0 - CHUNK) {
        p[1] += 3.0;
    }
    model.decode_cmp(input, &feats, &late, &mut ws, &mut b);
    for i in 1..MODEL_AGENTS {
        assert_eq!(a.loc[i], b.loc[i], "slot {i}");
        assert_eq!(a.logits[i], b.logits[i], "slot {i}");
    }
    // A change one chunk earlier reaches them.
    let mut early = base;
    for p in early.iter_mut().skip(t0 - 2 * CHUNK) {
        p[1] += 3.0;
    }
    model.decode_cmp(input, &feats, &early, &mut ws, &mut b);
    assert!((1..MODEL_AGENTS).any(|i| a.loc[i] != b.loc[i]));
}

#[test]
fn cmp_chunks_equals_cmp_where_it_decodes() {
    for (model, input) in [
        (random_model(), fixture_scenes().swap_remove(0)),
        (random_model_v2(), fixture_scenes_v2().swap_remove(0)),
        (random_model_v3(), fixture_scenes_v3().swap_remove(0)),
    ] {
        let mut ws = Workspace::new(&model);
        let mut feats = Box::new([0.0f32; SNAPSHOT_FEATURES]);
        model.backbone(&input, &mut ws, &mut feats);
        let r = straight(11.0);
        let (mut full, mut part) = (Decoded::boxed(), Decoded::boxed());
        model.decode_cmp(&input, &feats, &r, &mut ws, &mut full);
        model.decode_cmp_chunks(&input, &feats, &r, 6, &mut ws, &mut part);
        for i in 0..MODEL_AGENTS {
            for k in 0..MODES {
                assert_eq!(full.loc[i][k][..30], part.loc[i][k][..30], "slot {i}");
                assert_eq!(full.scale[i][k][..30], part.scale[i][k][..30], "slot {i}");
            }
        }
        if model.config.sv_chunks <= 6 {
            assert!(bytemuck::bytes_of(&*full) == bytemuck::bytes_of(&*part));
        } else {
            assert!(bytemuck::bytes_of(&*full) != bytemuck::bytes_of(&*part));
        }
    }
}
