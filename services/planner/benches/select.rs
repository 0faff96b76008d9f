//! Cost of the planner's selection at 32 surrounding vehicles, guarded vs the paper's, next to
//! the MPP decode it follows (same run, same core), so the figures compare across machines as
//! ratios: the selection must fit in the planner's deadline beside the decode.
//!
//! `cargo bench -p vigil-planner --bench select [-- --runs N]`
//!
//! Scene: a straight four-lane road, the ego at 12 m/s in lane 1 with 32 vehicles around it
//! (every lane, ahead and behind, at 8–16 m/s), two parked cars, the route along lane 1. Model:
//! `config/model/` (the shipped checkpoint), decoded once; the selection runs on that output.

use std::path::Path;
use std::time::Instant;

use vigil_interfaces::config::Config;
use vigil_interfaces::*;
use vigil_model::{Decoded, Model, Workspace, features};
use vigil_planner::guarded::Guarded;
use vigil_planner::select::Selector;

fn dense_scene(t_ns: i64) -> Box<SceneInput> {
    let mut s: Box<SceneInput> = boxed_zeroed();
    for k in 0..HISTORY {
        s.history_time_ns[k] = t_ns - (HISTORY - 1 - k) as i64 * DT_NS;
    }
    let at = |k: usize, x0: f32, y: f32, v: f32| AgentState {
        x: x0 - (HISTORY - 1 - k) as f32 * DT * v,
        y,
        yaw: 0.0,
        vx: v,
        vy: 0.0,
    };
    s.ego.length = 4.8;
    s.ego.width = 1.9;
    s.ego.wheelbase = 2.9;
    s.ego.valid = (1u32 << HISTORY) - 1;
    for k in 0..HISTORY {
        s.ego.history[k] = at(k, 0.0, 0.0, 12.0);
    }
    let mut n = 0;
    for lane in 0..4 {
        for j in 0..8 {
            let x = -45.0 + 13.0 * j as f32 + 3.0 * lane as f32;
            // Lane 1 (y = 0) is the ego's: leave room around it.
            if lane == 1 && x.abs() < 8.0 {
                continue;
            }
            let a = &mut s.agents[n];
            a.id = 100 + n as u32;
            a.kind = AgentKind::Vehicle as u8;
            a.length = 4.5;
            a.width = 1.8;
            a.valid = (1u32 << HISTORY) - 1;
            let v = 8.0 + ((n * 7) % 9) as f32;
            for k in 0..HISTORY {
                a.history[k] = at(k, x, 3.5 * lane as f32 - 3.5, v);
            }
            n += 1;
        }
    }
    s.num_agents = n.min(32) as u32;
    let mut np = 0;
    for lane in 0..4u32 {
        for j in 0..120 {
            let p = &mut s.lane_points[np];
            p.x = -100.0 + 2.5 * j as f32;
            p.y = 3.5 * lane as f32 - 3.5;
            p.lane_id = lane + 1;
            p.half_width = 1.75;
            p.speed_limit = 15.0;
            p.flags = if lane == 1 { lane_flags::ROUTE } else { 0 };
            if j == 119 {
                p.flags |= lane_flags::LANE_END;
            }
            p.kind = LaneKind::Lane as u8;
            np += 1;
        }
    }
    s.num_lane_points = np as u32;
    s.num_route = 1;
    s.route[0] = 2;
    s.num_obstacles = 2;
    for (k, x) in [60.0f32, 90.0].into_iter().enumerate() {
        s.obstacles[k] = Obstacle {
            x,
            y: -7.5,
            yaw: 0.0,
            length: 4.5,
            width: 1.9,
            kind: ObstacleKind::Parked as u32,
        };
    }
    s
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() as f64 - 1.0) * p).round() as usize]
}

fn main() {
    let runs = std::env::args()
        .skip_while(|a| a != "--runs")
        .nth(1)
        .and_then(|r| r.parse().ok())
        .unwrap_or(300usize);
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/model");
    let model = Model::load(&dir).expect("config/model");
    let cfg = Config::default();
    let scene = dense_scene(2_000_000_000);
    let input = features::build(&scene, model.config.features);
    let mut ws = Workspace::new(&model);
    let mut feats = Box::new([0.0f32; SNAPSHOT_FEATURES]);
    model.backbone(&input, &mut ws, &mut feats);
    let mut d = Decoded::boxed();
    let mut guarded = Guarded::new(&cfg);
    let mut paper = Selector::new(&cfg);
    let mut plan: Box<Plan> = boxed_zeroed();
    let t0 = scene.history_time_ns[HISTORY - 1];
    let time = |f: &mut dyn FnMut()| {
        for _ in 0..20 {
            f();
        }
        let mut v: Vec<f64> = (0..runs)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        (pct(&mut v, 0.5), pct(&mut v, 0.99))
    };
    let mpp = time(&mut || model.decode_mpp(&input, &feats, &mut ws, &mut d));
    let g = time(&mut || guarded.select(&scene, &input, &d, None, t0, &mut plan));
    let gates: Vec<u8> = plan.gates[..CANDIDATES].to_vec();
    let p = time(&mut || paper.select(&scene, &input, &d, t0, &mut plan));
    println!(
        "planner selection at {} SVs ({} agents in the scene), {runs} runs, one core",
        input.num_agents - 1,
        scene.num_agents
    );
    println!(
        "  MPP decode          p50 {:7.3} ms  p99 {:7.3} ms",
        mpp.0, mpp.1
    );
    println!(
        "  guarded selection   p50 {:7.3} ms  p99 {:7.3} ms  ({:.2}× MPP p50; {} candidates, gates {:?})",
        g.0,
        g.1,
        g.0 / mpp.0,
        CANDIDATES,
        gates
    );
    println!(
        "  paper selection     p50 {:7.3} ms  p99 {:7.3} ms  ({:.2}× MPP p50)",
        p.0,
        p.1,
        p.0 / mpp.0
    );
    println!(
        "  planner deadline    {} ms; MPP + guarded p99 {:.1} ms",
        cfg.deadline.plan_ms,
        mpp.1 + g.1
    );
}
