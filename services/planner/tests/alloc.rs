//! The planner's selection allocates nothing per plan: shaping, the route, the gates against
//! the map, obstacles, every SV mode and the observed agents, and the scoring run on buffers
//! sized when `Guarded` is built. (The MPP decode before it is covered by `vigil-model`'s own
//! allocation test.)

use std::path::Path;

use vigil_interfaces::config::Config;
use vigil_interfaces::testing::{CountingAlloc, counted, valid_scene};
use vigil_interfaces::*;
use vigil_model::{Decoded, Model, Workspace, features};
use vigil_planner::guarded::Guarded;

#[global_allocator]
static A: CountingAlloc = CountingAlloc;

#[test]
fn the_guarded_selection_allocates_nothing_per_plan() {
    assert!(counted(|| drop(std::hint::black_box(vec![0u8; 16]))) > 0);
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/model");
    let model = Model::load(&dir).expect("config/model");
    let scene = valid_scene(2_000_000_000);
    let input = features::build(&scene, model.config.features);
    let mut ws = Workspace::new(&model);
    let mut feats = Box::new([0.0f32; SNAPSHOT_FEATURES]);
    model.backbone(&input, &mut ws, &mut feats);
    let mut d = Decoded::boxed();
    model.decode_mpp(&input, &feats, &mut ws, &mut d);
    let mut g = Guarded::new(&Config::default());
    let mut plan: Box<Plan> = boxed_zeroed();
    let t0 = scene.history_time_ns[HISTORY - 1];
    g.select(&scene, &input, &d, None, t0, &mut plan);
    let active = plan.trajectory;
    let n = counted(|| {
        for _ in 0..50 {
            g.select(&scene, &input, &d, Some(&active), t0, &mut plan);
        }
    });
    // It planned: every candidate scored, one chosen, a whole trajectory.
    assert_eq!(plan.num_candidates as usize, CANDIDATES);
    assert_eq!(
        plan.status,
        PlanStatus::Ok as u8,
        "gates {:?}",
        &plan.gates[..CANDIDATES]
    );
    assert_eq!(plan.trajectory.num_points as usize, TRAJ_POINTS);
    assert_eq!(n, 0, "{n} allocations in 50 selections");
}
