//! The monitor's checks allocate nothing per snapshot: the rollout, the conflict checks
//! against every SV, obstacle and lane, and the known-answer probe run on buffers sized when
//! the checker is built.
//!
//! `vigil_interfaces::testing::CountingAlloc` counts the allocations of this thread.

use vigil_interfaces::config::Config;
use vigil_interfaces::testing::{CountingAlloc, counted};
use vigil_interfaces::*;
use vigil_model::Decoded;
use vigil_monitor::check::Checker;

#[global_allocator]
static A: CountingAlloc = CountingAlloc;

#[test]
fn checks_and_probe_allocate_nothing() {
    assert!(counted(|| drop(std::hint::black_box(vec![0u8; 16]))) > 0);
    let mut c = Checker::new(&Config::default());
    // A lane along +x, 8 SVs ahead and beside (one in the ego's path), an obstacle.
    let mut scene: Box<SceneInput> = boxed_zeroed();
    scene.ego.length = 4.8;
    scene.ego.width = 1.9;
    for k in 0..40 {
        scene.lane_points[k] = LanePoint {
            x: 5.0 * k as f32 - 20.0,
            y: 0.0,
            lane_id: 1,
            half_width: 1.8,
            speed_limit: 15.0,
            flags: if k == 39 { lane_flags::LANE_END } else { 0 },
            light: 0,
            kind: 0,
            _pad: 0,
        };
    }
    scene.num_lane_points = 40;
    scene.obstacles[0].x = 60.0;
    scene.obstacles[0].y = -1.0;
    scene.obstacles[0].length = 2.0;
    scene.obstacles[0].width = 1.0;
    scene.num_obstacles = 1;
    let mut input: Box<ModelInput> = boxed_zeroed();
    input.num_agents = 9;
    for i in 1..9 {
        input.agent_xy[i][HISTORY - 1] = [8.0 * i as f32, if i % 2 == 0 { 0.0 } else { 3.5 }];
        input.agent_attr[i][0] = 4.5;
        input.agent_attr[i][1] = 1.8;
        input.agent_index[i] = i as i32;
    }
    let d: Box<Decoded> = Decoded::boxed();
    let mut traj: Box<Trajectory> = boxed_zeroed();
    traj.num_points = TRAJ_POINTS as u32;
    for (i, p) in traj.points.iter_mut().enumerate() {
        let t = i as f32 * DT;
        *p = TrajPoint {
            t,
            x: 10.0 * t,
            v: 10.0,
            ..Default::default()
        };
    }
    let mut v: Box<SafetyVerdict> = boxed_zeroed();
    let mut tick = |now: i64, v: &mut SafetyVerdict| {
        c.rollout(&input, &traj, now);
        c.check(&scene, &input, &d, &traj, now, v);
        v.probe_agent = c.probe(&scene, &input, &d);
    };
    tick(0, &mut v);
    let n = counted(|| {
        for k in 1..100 {
            tick(k * 100_000_000, &mut v);
        }
    });
    // The checks ran and found the SV in the ego's lane.
    assert_eq!(v.status, VerdictStatus::Danger as u8);
    assert_eq!(v.probe_agent, 1);
    assert_eq!(n, 0, "{n} allocations in 99 checks");
}
