//! Shared pieces of the multi-process tests: a scripted scene source (a straight three-lane
//! road, an ego that follows the stack's trajectory exactly, scripted surrounding vehicles)
//! and helpers to start stacks under their own prefixes.

#![allow(dead_code)]

use std::path::PathBuf;

use vigil_client::{StackBuilder, StackClient, StackProcess};
use vigil_interfaces::*;

/// Root of the repository.
pub fn root() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

/// Overrides every test stack uses: deadlines and watchdog generous enough that a loaded CI
/// machine running several stacks at once misses none (these tests check the scheduling logic
/// in lockstep, not latency — `vigil bench` measures that).
pub fn lockstep_overrides() -> Vec<String> {
    [
        "deadline.snapshot_ms=3000",
        "deadline.verdict_ms=3000",
        "deadline.plan_ms=3000",
        "watchdog.heartbeat_timeout_ms=10000",
        "scheduling.max_clock_lead_ms=0",
        "log.level=warn",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

/// How a test starts a stack under `prefix` with `extra` overrides (the test overrides, the
/// model of `VIGIL_TEST_MODEL` if set); add `.record(..)`, `.stderr(..)`, … before spawning.
pub fn builder(prefix: &str, extra: &[&str]) -> StackBuilder {
    let mut o = lockstep_overrides();
    o.extend(extra.iter().map(|s| s.to_string()));
    if let Ok(m) = std::env::var("VIGIL_TEST_MODEL") {
        o.push(format!("model.path={m}"));
    }
    StackProcess::builder(PathBuf::from(env!("CARGO_BIN_EXE_vigil")))
        .config(root().join("config/default.toml"))
        .overrides(&o)
        .prefix(prefix)
}

/// Start a stack under `prefix` with `extra` overrides and connect to it.
pub fn start(prefix: &str, extra: &[&str]) -> (StackProcess, StackClient) {
    builder(prefix, extra)
        .spawn_ready("test_source")
        .expect("stack ready")
}

/// The `vigil` executable, run from the repository root with a clean environment.
pub fn vigil() -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_vigil"));
    c.current_dir(root());
    c.env_remove("RUST_LOG").env_remove("VIGIL_IPC_PREFIX");
    c
}

/// A scripted surrounding vehicle: position and heading as a function of time (s).
pub struct Scripted {
    pub id: u32,
    pub at: Box<dyn Fn(f32) -> (f32, f32, f32)>,
}

/// The scripted world.
pub struct World {
    pub t: f32,
    pub seq: u64,
    pub episode: u32,
    ego_hist: Vec<AgentState>,
    pub agents: Vec<Scripted>,
    scene: Box<SceneInput>,
}

pub const LANE_W: f32 = 3.5;

impl World {
    /// Ego at x = 0 on lane y = 0 at `speed`, history as if it had driven at that speed.
    pub fn new(speed: f32, agents: Vec<Scripted>) -> Self {
        let ego_hist = (0..HISTORY)
            .map(|k| {
                let t = (k as f32 - (HISTORY - 1) as f32) * DT;
                AgentState {
                    x: speed * t,
                    y: 0.0,
                    yaw: 0.0,
                    vx: speed,
                    vy: 0.0,
                }
            })
            .collect();
        let mut w = Self {
            t: 0.0,
            seq: 0,
            episode: 0,
            ego_hist,
            agents,
            scene: boxed_zeroed(),
        };
        w.build_static();
        w
    }

    fn build_static(&mut self) {
        let s = &mut self.scene;
        let mut n = 0;
        for (lane, y) in [(1u32, 0.0f32), (2, LANE_W), (3, -LANE_W)] {
            for j in 0..300 {
                let p = &mut s.lane_points[n];
                *p = LanePoint {
                    x: -60.0 + 3.0 * j as f32,
                    y,
                    lane_id: lane,
                    half_width: LANE_W / 2.0,
                    speed_limit: 20.0,
                    flags: if lane == 1 { lane_flags::ROUTE } else { 0 },
                    light: LightState::None as u8,
                    kind: LaneKind::Lane as u8,
                    _pad: 0,
                };
                if j == 299 {
                    p.flags |= lane_flags::LANE_END;
                }
                n += 1;
            }
        }
        s.num_lane_points = n as u32;
        s.num_route = 1;
        s.route[0] = 1;
        s.ego.length = 4.8;
        s.ego.width = 1.9;
        s.ego.wheelbase = 2.9;
    }

    /// The scene of the current tick.
    pub fn scene(&mut self) -> (Header, &SceneInput) {
        let t_ns = (self.t as f64 * 1e9).round() as i64 + 10_000_000_000;
        let s = &mut self.scene;
        s.episode = self.episode;
        for k in 0..HISTORY {
            s.history_time_ns[k] = t_ns - (HISTORY - 1 - k) as i64 * DT_NS;
        }
        s.ego.valid = (1 << HISTORY) - 1;
        for k in 0..HISTORY {
            s.ego.history[k] = self.ego_hist[self.ego_hist.len() - HISTORY + k];
        }
        s.num_agents = self.agents.len() as u32;
        for (i, a) in self.agents.iter().enumerate() {
            let ag = &mut s.agents[i];
            ag.id = a.id;
            ag.kind = AgentKind::Vehicle as u8;
            ag.length = 4.6;
            ag.width = 1.9;
            ag.valid = (1 << HISTORY) - 1;
            for k in 0..HISTORY {
                let tk = self.t - (HISTORY - 1 - k) as f32 * DT;
                let (x, y, yaw) = (a.at)(tk);
                let (x2, y2, _) = (a.at)(tk + 0.01);
                ag.history[k] = AgentState {
                    x,
                    y,
                    yaw,
                    vx: (x2 - x) / 0.01,
                    vy: (y2 - y) / 0.01,
                };
            }
        }
        (Header::new(self.seq, t_ns), &self.scene)
    }

    /// Advance one tick with the ego tracking `traj` perfectly.
    pub fn advance(&mut self, traj: &Trajectory) {
        let p = if traj.num_points >= 2 {
            traj.points[1]
        } else {
            traj.points[0]
        };
        let v = p.v.max(0.0);
        self.ego_hist.push(AgentState {
            x: p.x,
            y: p.y,
            yaw: p.yaw,
            vx: v * p.yaw.cos(),
            vy: v * p.yaw.sin(),
        });
        self.t += DT;
        self.seq += 1;
    }

    /// The ego's current state.
    pub fn ego(&self) -> AgentState {
        *self.ego_hist.last().unwrap()
    }
}

/// A vehicle driving straight along lane `y` from `x0` at `v`.
pub fn straight(id: u32, x0: f32, y: f32, v: f32) -> Scripted {
    Scripted {
        id,
        at: Box::new(move |t| (x0 + v * t, y, 0.0)),
    }
}

/// Files this prefix left in /dev/shm, other than iceoryx2's 16-byte global management file
/// (which each prefix keeps by design).
pub fn stale_shm(prefix: &str) -> Vec<String> {
    let tag = format!("vgl_{prefix}_");
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().to_string())
                .filter(|n| n.starts_with(&tag) && !n.ends_with(".global_mgmt"))
                .collect()
        })
        .unwrap_or_default()
}
