//! Parity of the Rust forward pass with the PyTorch reference (`tools/train`), on the committed
//! fixtures of `tests/fixtures/` (no PyTorch needed): backbone features, MPP and CMP outputs of
//! every valid agent within 1e-4 max abs, for the v1, v2 and v3 settings; for fixtures that
//! carry them (v3), also CMP limited to the monitor's 6 chunks (`decode_cmp_chunks`), whose
//! logits are the v3 monitor logits.

mod common;

use std::path::Path;

use common::*;
use vigil_interfaces::*;
use vigil_model::{Decoded, Model, Workspace};

const TOL: f32 = 1e-4;

/// Run every sample of `fixture` through `model` and compare; returns the max abs error per
/// output name.
fn check(model: &Model, fixture: &Path) -> Vec<(&'static str, f32)> {
    let fx = Fixture::load(fixture);
    let mut ws = Workspace::new(model);
    let mut feats = Box::new([0.0f32; SNAPSHOT_FEATURES]);
    let mut mpp = Decoded::boxed();
    let mut cmp = Decoded::boxed();
    let mut cmp6 = Decoded::boxed();
    let with6 = fx.tensors.contains_key("cmp6_loc");
    let names = [
        "features",
        "mpp_loc",
        "mpp_scale",
        "mpp_logits",
        "cmp_loc",
        "cmp_scale",
        "cmp_logits",
        "cmp6_loc",
        "cmp6_scale",
        "cmp6_logits",
    ];
    let names = &names[..if with6 { 10 } else { 7 }];
    let mut worst = vec![0.0f32; names.len()];
    for (f, input) in fx.inputs.iter().enumerate() {
        model.backbone(input, &mut ws, &mut feats);
        // Decode from the reference features too? No: from ours, as in deployment; errors add up.
        model.decode_mpp(input, &feats, &mut ws, &mut mpp);
        model.decode_cmp(input, &feats, &fx.rollout(f), &mut ws, &mut cmp);
        let per_traj = MODES * HORIZON * 2;
        let mut errs = vec![
            max_abs_valid(
                input,
                &feats[..],
                fx.sample("features", f),
                (MODES + 1) * HIDDEN,
            ),
            max_abs_valid(
                input,
                bytemuck::cast_slice(&mpp.loc),
                fx.sample("mpp_loc", f),
                per_traj,
            ),
            max_abs_valid(
                input,
                bytemuck::cast_slice(&mpp.scale),
                fx.sample("mpp_scale", f),
                per_traj,
            ),
            max_abs_valid(
                input,
                bytemuck::cast_slice(&mpp.logits),
                fx.sample("mpp_logits", f),
                MODES,
            ),
            max_abs_valid(
                input,
                bytemuck::cast_slice(&cmp.loc),
                fx.sample("cmp_loc", f),
                per_traj,
            ),
            max_abs_valid(
                input,
                bytemuck::cast_slice(&cmp.scale),
                fx.sample("cmp_scale", f),
                per_traj,
            ),
            max_abs_valid(
                input,
                bytemuck::cast_slice(&cmp.logits),
                fx.sample("cmp_logits", f),
                MODES,
            ),
        ];
        if with6 {
            model.decode_cmp_chunks(input, &feats, &fx.rollout(f), 6, &mut ws, &mut cmp6);
            for (out, name, per) in [
                (bytemuck::cast_slice(&cmp6.loc), "cmp6_loc", per_traj),
                (bytemuck::cast_slice(&cmp6.scale), "cmp6_scale", per_traj),
                (bytemuck::cast_slice(&cmp6.logits), "cmp6_logits", MODES),
            ] {
                errs.push(max_abs_valid(input, out, fx.sample(name, f), per));
            }
        }
        println!(
            "sample {f} ({} agents): {:?}",
            input.num_agents,
            names.iter().zip(&errs).collect::<Vec<_>>()
        );
        for (w, e) in worst.iter_mut().zip(&errs) {
            *w = w.max(*e);
        }
    }
    names.iter().copied().zip(worst).collect()
}

fn assert_within(errs: &[(&str, f32)]) {
    for (name, e) in errs {
        println!("{name}: max abs {e:.3e}");
    }
    for (name, e) in errs {
        assert!(*e <= TOL, "{name}: max abs error {e:.3e} > {TOL:e}");
    }
}

/// v1 settings (every SV decoded over the whole horizon).
#[test]
fn parity_random_weights() {
    let dir = crate_path("tests/fixtures/random");
    let model = Model::load(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    assert_eq!(model.config.version, 1);
    let errs = check(&model, &dir.join("parity.safetensors"));
    assert_within(&errs);
}

/// v2 settings (`sv_chunks` 6, only the ego's neighbours decoded), the same weights.
#[test]
fn parity_random_weights_v2() {
    let dir = crate_path("tests/fixtures/random_v2");
    let model = Model::load(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    assert_eq!(
        (model.config.version, model.config.sv_chunks),
        (2, 6),
        "a v2 fixture"
    );
    let errs = check(&model, &dir.join("parity.safetensors"));
    assert_within(&errs);
}

/// v2 settings with `decode_neighbours` 4 (only the first 4 of the ego's ranked neighbours
/// decoded), the v2 weights, against PyTorch on busy recorded scenes (8 ego neighbours); the
/// same scenes decoded with all 8 neighbours must differ, so the setting is what is checked.
#[test]
fn parity_random_weights_v2_four_neighbours() {
    let dir = crate_path("tests/fixtures/random_v2");
    let fixture = dir.join("parity_n4.safetensors");
    let mut w = vigil_model::Weights::load(&dir).unwrap();
    let all = Model::from_weights(&w).unwrap();
    w.config.decode_neighbours = 4;
    let four = Model::from_weights(&w).unwrap();
    assert_within(&check(&four, &fixture));
    let worst = check(&all, &fixture)
        .iter()
        .map(|e| e.1)
        .fold(0.0f32, f32::max);
    assert!(
        worst > 1e-2,
        "decoding all 8 neighbours matches the 4-neighbour fixture (max err {worst}): the fixture does not test the cap"
    );
}

/// v3 settings (SVs over the whole horizon, only the ego's neighbours; the monitor logits at
/// 6 chunks), the same weights; CMP to 6 chunks checked too.
#[test]
fn parity_random_weights_v3() {
    let dir = crate_path("tests/fixtures/random_v3");
    let model = Model::load(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    assert_eq!(
        (
            model.config.version,
            model.config.sv_chunks,
            model.monitor_chunks()
        ),
        (3, CHUNKS, Some(6)),
        "a v3 fixture"
    );
    let errs = check(&model, &dir.join("parity.safetensors"));
    assert_eq!(errs.len(), 10, "the v3 fixture carries CMP to 6 chunks");
    assert_within(&errs);
}

/// The shipped checkpoint `config/model/` against `tests/fixtures/parity.safetensors`; skipped
/// while either is absent. `VIGIL_PARITY_MODEL=dir VIGIL_PARITY_FIXTURE=file` checks another pair
/// (e.g. a training run's export before it is shipped).
#[test]
fn parity_trained_weights() {
    let fixture = std::env::var_os("VIGIL_PARITY_FIXTURE").map_or_else(
        || crate_path("tests/fixtures/parity.safetensors"),
        Into::into,
    );
    let dir = std::env::var_os("VIGIL_PARITY_MODEL").map_or_else(config_model_dir, Into::into);
    if !fixture.exists() || !dir.join("model.safetensors").exists() {
        println!(
            "SKIP: no trained checkpoint fixture yet ({} / {})",
            fixture.display(),
            dir.display()
        );
        return;
    }
    let model = Model::load(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    let errs = check(&model, &fixture);
    assert_within(&errs);
}
