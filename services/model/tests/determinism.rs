//! Two runs are bit-identical: same workspace, a fresh workspace, another scene in between.

mod common;

use common::*;
use vigil_interfaces::*;
use vigil_model::{Decoded, Model, Workspace};

fn run(
    model: &Model,
    input: &ModelInput,
    ws: &mut Workspace,
) -> (Vec<u32>, Box<Decoded>, Box<Decoded>) {
    let mut feats = Box::new([0.0f32; SNAPSHOT_FEATURES]);
    let mut mpp = Decoded::boxed();
    let mut cmp = Decoded::boxed();
    model.backbone(input, ws, &mut feats);
    model.decode_mpp(input, &feats, ws, &mut mpp);
    model.decode_cmp(input, &feats, &straight(8.0), ws, &mut cmp);
    (feats.iter().map(|x| x.to_bits()).collect(), mpp, cmp)
}

#[test]
fn runs_are_bit_identical() {
    runs_are_bit_identical_for(random_model(), fixture_scenes());
    runs_are_bit_identical_for(random_model_v2(), fixture_scenes_v2());
    runs_are_bit_identical_for(random_model_v3(), fixture_scenes_v3());
}

fn runs_are_bit_identical_for(model: Model, scenes: Vec<Box<ModelInput>>) {
    let mut ws = Workspace::new(&model);
    let first = run(&model, &scenes[0], &mut ws);
    let _other = run(&model, &scenes[1], &mut ws);
    let again = run(&model, &scenes[0], &mut ws);
    let mut ws2 = Workspace::new(&model);
    let fresh = run(&model, &scenes[0], &mut ws2);
    for (name, b) in [("same workspace", &again), ("fresh workspace", &fresh)] {
        assert!(first.0 == b.0, "{name}: features differ");
        assert!(
            bytemuck::bytes_of(&*first.1) == bytemuck::bytes_of(&*b.1),
            "{name}: MPP differs"
        );
        assert!(
            bytemuck::bytes_of(&*first.2) == bytemuck::bytes_of(&*b.2),
            "{name}: CMP differs"
        );
    }
    // A model loaded twice computes the same bits too.
    let model2 = Model::from_weights(&vigil_model::Weights {
        config: model.config.clone(),
        tensors: vigil_model::Weights::load(&crate_path(if model.config.version == 1 {
            "tests/fixtures/random"
        } else {
            "tests/fixtures/random_v2"
        }))
        .unwrap()
        .tensors,
    })
    .unwrap();
    let other_model = run(&model2, &scenes[0], &mut ws2);
    assert!(bytemuck::bytes_of(&*first.1) == bytemuck::bytes_of(&*other_model.1));
}

/// A hash of every output bit of the three passes on every fixture scene.
fn outputs_hash(model: &Model) -> (u64, Vec<f32>) {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    let mut ws = Workspace::new(model);
    let mut sample = Vec::new();
    for input in fixture_scenes() {
        let (f, mpp, cmp) = run(model, &input, &mut ws);
        f.hash(&mut h);
        bytemuck::bytes_of(&*mpp).hash(&mut h);
        bytemuck::bytes_of(&*cmp).hash(&mut h);
        sample.extend(mpp.loc[1][0].iter().flatten());
    }
    // The v2 settings too.
    let v2 = random_model_v2();
    for input in fixture_scenes_v2() {
        let (f, mpp, cmp) = run(&v2, &input, &mut ws);
        f.hash(&mut h);
        bytemuck::bytes_of(&*mpp).hash(&mut h);
        bytemuck::bytes_of(&*cmp).hash(&mut h);
        sample.extend(mpp.loc[1][0].iter().flatten());
    }
    (h.finish(), sample)
}

/// The AVX2 kernels and their portable emulation give the same bits (the emulation is what a CPU
/// without AVX2 runs); the AVX-512 edge kernel agrees with them to rounding. Each instruction
/// set runs in a child process (`VIGIL_SIMD` is read once per process).
#[test]
fn instruction_sets_agree() {
    let model = random_model();
    if std::env::var_os("VIGIL_SIMD_CHILD").is_some() {
        let (h, s) = outputs_hash(&model);
        println!("HASH {h:016x}");
        println!(
            "SAMPLE {}",
            s.iter()
                .map(|x| x.to_bits().to_string())
                .collect::<Vec<_>>()
                .join(",")
        );
        return;
    }
    let child = |level: &str| -> (String, Vec<f32>) {
        let out = std::process::Command::new(std::env::current_exe().unwrap())
            .args([
                "--exact",
                "instruction_sets_agree",
                "--nocapture",
                "--test-threads=1",
            ])
            .env("VIGIL_SIMD_CHILD", "1")
            .env("VIGIL_SIMD", level)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        let hash = text
            .lines()
            .find_map(|l| l.split("HASH ").nth(1))
            .unwrap_or_else(|| panic!("{level}: {text} {}", String::from_utf8_lossy(&out.stderr)))
            .to_string();
        let sample = text
            .lines()
            .find_map(|l| l.strip_prefix("SAMPLE "))
            .unwrap()
            .split(',')
            .map(|v| f32::from_bits(v.parse().unwrap()))
            .collect();
        (hash, sample)
    };
    let (avx2, s2) = child("avx2");
    let (base, _) = child("baseline");
    let (best, sb) = child("best");
    println!("avx2 {avx2}  baseline {base}  best {best}");
    assert_eq!(avx2, base, "the AVX2 kernels and the emulation differ");
    let d = s2
        .iter()
        .zip(&sb)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(d < 1e-4, "best instruction set vs AVX2: {d}");
}
