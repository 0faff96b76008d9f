//! The forward calls allocate nothing: every buffer lives in `Workspace`, allocated once.
//!
//! `vigil_interfaces::testing::CountingAlloc` counts the allocations of this thread.

mod common;

use common::*;
use vigil_interfaces::testing::{CountingAlloc, counted};
use vigil_interfaces::*;
use vigil_model::{Decoded, Workspace};

#[global_allocator]
static A: CountingAlloc = CountingAlloc;

#[test]
fn forward_passes_allocate_nothing() {
    for (model, scenes) in [
        (random_model(), fixture_scenes()),
        (random_model_v2(), fixture_scenes_v2()),
        (random_model_v3(), fixture_scenes_v3()),
    ] {
        let mut ws = Workspace::new(&model);
        let mut feats = Box::new([0.0f32; SNAPSHOT_FEATURES]);
        let mut out = Decoded::boxed();
        let rollout = straight(10.0);
        // The very first calls, right after Workspace::new, on every kind of scene.
        for input in &scenes {
            let n = counted(|| {
                model.backbone(input, &mut ws, &mut feats);
                model.decode_mpp(input, &feats, &mut ws, &mut out);
                model.decode_cmp(input, &feats, &rollout, &mut ws, &mut out);
                model.decode_cmp_chunks(input, &feats, &rollout, 6, &mut ws, &mut out);
            });
            assert_eq!(
                n, 0,
                "{n} allocations in the forward passes (v{}, {} agents)",
                model.config.version, input.num_agents
            );
        }
    }
    // The counter works.
    assert!(counted(|| drop(std::hint::black_box(vec![1u8; 10]))) >= 1);
}
