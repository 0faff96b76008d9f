//! Two runs are bit-identical: same workspace, a fresh workspace, another scene in between.

mod common;

use common::*;
use vigil_interfaces::*;
use vigil_model::{Decoded, Model, Workspace};

fn run(model: &Model, input: &ModelInput, ws: &mut Workspace) -> (Vec<u32>, Box<Decoded>, Box<Decoded>) {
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
    let model = random_model();
    let scenes = fixture_scenes();
    let mut ws = Workspace::new(&model);
    let first = run(&model, &scenes[0], &mut ws);
    let _other = run(&model, &scenes[1], &mut ws);
    let again = run(&model, &scenes[0], &mut ws);
    let mut ws2 = Workspace::new(&model);
    let fresh = run(&model, &scenes[0], &mut ws2);
    for (name, b) in [("same workspace", &again), ("fresh workspace", &fresh)] {
        assert!(first.0 == b.0, "{name}: features differ");
        assert!(bytemuck::bytes_of(&*first.1) == bytemuck::bytes_of(&*b.1), "{name}: MPP differs");
        assert!(bytemuck::bytes_of(&*first.2) == bytemuck::bytes_of(&*b.2), "{name}: CMP differs");
    }
    // A model loaded twice computes the same bits too.
    let model2 = random_model();
    let other_model = run(&model2, &scenes[0], &mut ws2);
    assert!(bytemuck::bytes_of(&*first.1) == bytemuck::bytes_of(&*other_model.1));
}
