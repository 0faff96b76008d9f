//! The v1 feature rules reproduce the featuriser of commit b512df3 byte for byte, so the
//! shipped v1 checkpoint sees exactly what it saw when its closed-loop result was measured.
//!
//! The oracle is that commit's code, not the code under test: `fixtures/features_v1/scenes.bin`
//! holds simulator scenes (every scenario type of the val suite at three times) and synthetic
//! ones (a fast car closing from behind, an oncoming car, a parked car on the route, 40 agents,
//! no route, a partial ego history), each with the `ModelInput` that b512df3's `features.rs`
//! made of it (`fixtures/features_v1/make.sh` rebuilds the file from that commit).

#![forbid(unsafe_code)]

use std::path::Path;

use vigil_interfaces::*;
use vigil_model::features::{Rules, Scratch, build_into};

/// Reads a zero-run encoded record of `size` bytes at `*at` (format: see `gen.rs`).
fn decode(data: &[u8], at: &mut usize, size: usize) -> Vec<u8> {
    let word = |at: &mut usize| {
        let w = u32::from_le_bytes(data[*at..*at + 4].try_into().unwrap()) as usize;
        *at += 4;
        w
    };
    let mut out = Vec::with_capacity(size);
    while out.len() < size {
        let zeros = word(at);
        let lit = word(at);
        out.resize(out.len() + zeros, 0);
        out.extend_from_slice(&data[*at..*at + lit]);
        *at += lit;
    }
    assert_eq!(out.len(), size, "record overruns its size");
    out
}

fn fixture() -> Vec<(Box<SceneInput>, Box<ModelInput>)> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/features_v1/scenes.bin");
    let data = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&data[..4], b"VGF1");
    let word = |k: usize| u32::from_le_bytes(data[4 * k..4 * k + 4].try_into().unwrap()) as usize;
    let (count, scene_size, input_size) = (word(1), word(2), word(3));
    assert_eq!(
        scene_size,
        size_of::<SceneInput>(),
        "SceneInput changed size since the fixture"
    );
    assert_eq!(
        input_size,
        size_of::<ModelInput>(),
        "ModelInput changed size since the fixture"
    );
    let mut at = 16;
    let mut out = vec![];
    for _ in 0..count {
        let mut s: Box<SceneInput> = boxed_zeroed();
        let mut m: Box<ModelInput> = boxed_zeroed();
        bytemuck::bytes_of_mut(&mut *s).copy_from_slice(&decode(&data, &mut at, scene_size));
        bytemuck::bytes_of_mut(&mut *m).copy_from_slice(&decode(&data, &mut at, input_size));
        out.push((s, m));
    }
    assert_eq!(at, data.len(), "trailing bytes");
    out
}

/// The first field whose bytes differ (for a readable failure).
fn first_difference(a: &ModelInput, b: &ModelInput) -> String {
    let (x, y) = (bytemuck::bytes_of(a), bytemuck::bytes_of(b));
    let i = x.iter().zip(y).position(|(p, q)| p != q).unwrap_or(x.len());
    format!("first differing byte {i} of {}", x.len())
}

#[test]
fn v1_rules_reproduce_b512df3_byte_for_byte() {
    let cases = fixture();
    assert!(cases.len() >= 40, "{} scenes", cases.len());
    let mut scratch = Scratch::new(Rules::V1);
    let mut got: Box<ModelInput> = boxed_zeroed();
    // Twice over, with one scratch: reused buffers change nothing.
    for pass in 0..2 {
        for (k, (scene, want)) in cases.iter().enumerate() {
            build_into(scene, &mut got, &mut scratch);
            assert!(
                bytemuck::bytes_of(&*got) == bytemuck::bytes_of(&**want),
                "pass {pass}, scene {k}: {}",
                first_difference(&got, want)
            );
        }
    }
}

#[test]
fn v2_rules_differ_from_v1_on_the_fixture() {
    // So the test above can tell the rules apart: the fixture's scenes exercise what v2
    // changes (route spacing everywhere there is a route; the ego's neighbour lists on some).
    let cases = fixture();
    let mut scratch = Scratch::new(Rules::V2);
    let mut got: Box<ModelInput> = boxed_zeroed();
    let (mut route, mut aa, mut obs) = (0, 0, 0);
    for (scene, want) in &cases {
        build_into(scene, &mut got, &mut scratch);
        route += usize::from(got.route_xy != want.route_xy);
        aa += usize::from(got.aa_index[0] != want.aa_index[0]);
        obs += usize::from(got.obs_index[0] != want.obs_index[0]);
        // Everything v2 does not touch is the same.
        assert_eq!(got.agent_xy, want.agent_xy);
        assert_eq!(got.lane_xy, want.lane_xy);
        assert_eq!(got.aa_index[1..], want.aa_index[1..]);
        assert_eq!(got.la_index, want.la_index);
        assert_eq!(got.obs_index[1..], want.obs_index[1..]);
    }
    eprintln!(
        "v2 differs from v1: route {route}, ego agents {aa}, ego obstacles {obs} of {}",
        cases.len()
    );
    assert!(route >= cases.len() / 2 && aa >= 1 && obs >= 1);
}
