//! The planner interface the simulator drives, and the in-process baselines.
//!
//! Each tick the simulator hands a planner the tick's [`Header`] and [`SceneInput`] (exactly
//! what the service would receive) plus a [`WorldView`] of the simulator's ground truth. A
//! planner returns a [`PlanOutput`]: a wire [`Trajectory`] in the scene frame starting at the
//! scene time, and optional extras for plots and counters. Planners that stand for the service
//! (the iceoryx2 lockstep planner) must use only the header and the scene; the baselines here
//! may look at the world.

use vigil_interfaces::{Header, SceneInput, Trajectory};

use crate::agent::{AgentState, EgoState};
use crate::expert::{Expert, ExpertConfig};
use crate::log::Log;
use crate::scenario::{DT, Scenario, WARMUP_TICKS};
use crate::tracker::{PlanPoint, to_trajectory};

/// Ground truth of the tick, for in-process planners.
#[derive(Debug, Clone, Copy)]
pub struct WorldView<'a> {
    pub scenario: &'a Scenario,
    pub log: &'a Log,
    /// Scenario tick (0 = start, after the warm-up).
    pub tick: usize,
    /// Scenario time, seconds.
    pub time: f64,
    pub ego: &'a EgoState,
    /// Every agent now, sorted by id.
    pub agents: &'a [AgentState],
}

/// One candidate plan of a tick, for plots: its path (scene frame), why it was gated
/// (`vigil_interfaces::candidate_gates` bits, 0 when it passed), whether it is one of the
/// network's modes (else a rule-based candidate) and whether it was the one chosen.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    pub xy: Vec<[f32; 2]>,
    pub gates: u8,
    pub learned: bool,
    pub chosen: bool,
}

/// What a planner returns for one tick.
#[derive(Debug, Clone)]
pub struct PlanOutput {
    /// The trajectory the ego tracks: scene frame, `t0_ns` = scene time, 0.1 s steps.
    pub trajectory: Trajectory,
    /// The candidate plans of the latest plan, for plots.
    pub candidates: Vec<Candidate>,
    /// Predicted agent paths (xy, scene frame), for plots.
    pub predictions: Vec<Vec<[f32; 2]>>,
    /// `vigil_interfaces::events` bits of this tick (e.g. `REPLANNED`, `FALLBACK`).
    pub events: u32,
    /// The safety monitor's predictions made this tick, by agent id (scene frame, steps
    /// 1..=HORIZON): what the prediction error of the monitor is measured on.
    pub monitor_predictions: Vec<(u32, Vec<[f32; 2]>)>,
}

impl PlanOutput {
    /// An output carrying only a trajectory.
    pub fn new(trajectory: Trajectory) -> Self {
        Self {
            trajectory,
            candidates: vec![],
            predictions: vec![],
            events: 0,
            monitor_predictions: vec![],
        }
    }
}

/// Something that plans the ego closed-loop.
pub trait Planner {
    /// The name used on the command line and in reports.
    fn name(&self) -> &str;
    /// A new scenario starts (its log is complete; the first `plan` call is tick 0).
    fn reset(&mut self, scenario: &Scenario, log: &Log) -> anyhow::Result<()>;
    /// Plan the tick `header.seq` at scene time `header.scene_time_ns`.
    fn plan(
        &mut self,
        header: &Header,
        scene: &SceneInput,
        world: &WorldView<'_>,
    ) -> anyhow::Result<PlanOutput>;
    /// Counters for the run summary's last line, e.g. `[("replans", 42)]`; printed in order.
    fn counters(&self) -> Vec<(String, u64)> {
        vec![]
    }
}

/// The planner names the simulator knows.
pub const PLANNERS: &[&str] = &["log", "expert", "cv"];

/// An unknown `--planner`.
#[derive(Debug, thiserror::Error)]
#[error("unknown planner `{0}` (known: {list})", list = PLANNERS.join(", "))]
pub struct UnknownPlanner(pub String);

/// The in-process planner called `name`.
pub fn by_name(name: &str) -> Result<Box<dyn Planner>, UnknownPlanner> {
    match name {
        "log" => Ok(Box::new(LogPlanner)),
        "expert" => Ok(Box::new(ExpertPlanner::default())),
        "cv" => Ok(Box::new(CvPlanner)),
        other => Err(UnknownPlanner(other.to_string())),
    }
}

/// Replays the expert's logged drive: the upper bound the metric should give ~100.
#[derive(Debug, Default)]
pub struct LogPlanner;

impl Planner for LogPlanner {
    fn name(&self) -> &str {
        "log"
    }
    fn reset(&mut self, _: &Scenario, _: &Log) -> anyhow::Result<()> {
        Ok(())
    }
    fn plan(
        &mut self,
        header: &Header,
        _: &SceneInput,
        w: &WorldView<'_>,
    ) -> anyhow::Result<PlanOutput> {
        let i0 = w.tick + WARMUP_TICKS;
        let wb = w.scenario.ego.wheelbase;
        let last = w.log.len() - 1;
        let pts: Vec<PlanPoint> = (0..=80)
            .map(|k| {
                let i = i0 + k;
                let t = k as f64 * DT;
                if i <= last {
                    let e = &w.log.ego[i];
                    PlanPoint {
                        t,
                        x: e.x,
                        y: e.y,
                        yaw: e.yaw,
                        v: e.v,
                        a: e.a,
                        kappa: e.steer.tan() / wb,
                    }
                } else {
                    let e = &w.log.ego[last];
                    let dt = (i - last) as f64 * DT;
                    PlanPoint {
                        t,
                        x: e.x + e.v * dt * e.yaw.cos(),
                        y: e.y + e.v * dt * e.yaw.sin(),
                        yaw: e.yaw,
                        v: e.v,
                        a: 0.0,
                        kappa: 0.0,
                    }
                }
            })
            .collect();
        Ok(PlanOutput::new(to_trajectory(&pts, header.scene_time_ns)))
    }
}

/// The rule-based expert, closed loop.
#[derive(Debug, Default)]
pub struct ExpertPlanner {
    expert: Option<Expert>,
}

impl Planner for ExpertPlanner {
    fn name(&self) -> &str {
        "expert"
    }
    fn reset(&mut self, scn: &Scenario, log: &Log) -> anyhow::Result<()> {
        // Replay the warm-up through the expert so its state (route cursor, lane change under
        // way, yellow-light decision) is the one it had at tick 0 of its log.
        let mut e = Expert::new(scn, ExpertConfig::default());
        for i in 0..WARMUP_TICKS {
            let t = Scenario::time(i as i64 - WARMUP_TICKS as i64);
            e.plan(&scn.net, t, &log.ego[i], &log.frames[i], &scn.obstacles);
        }
        self.expert = Some(e);
        Ok(())
    }
    fn plan(
        &mut self,
        header: &Header,
        _: &SceneInput,
        w: &WorldView<'_>,
    ) -> anyhow::Result<PlanOutput> {
        let e = self
            .expert
            .as_mut()
            .ok_or_else(|| anyhow::anyhow!("expert planner used before reset"))?;
        let p = e.plan(
            &w.scenario.net,
            w.time,
            w.ego,
            w.agents,
            &w.scenario.obstacles,
        );
        Ok(PlanOutput::new(to_trajectory(
            &p.points,
            header.scene_time_ns,
        )))
    }
}

/// Constant velocity straight ahead: a deliberately poor baseline that sees only the scene.
#[derive(Debug, Default)]
pub struct CvPlanner;

impl Planner for CvPlanner {
    fn name(&self) -> &str {
        "cv"
    }
    fn reset(&mut self, _: &Scenario, _: &Log) -> anyhow::Result<()> {
        Ok(())
    }
    fn plan(
        &mut self,
        header: &Header,
        scene: &SceneInput,
        _: &WorldView<'_>,
    ) -> anyhow::Result<PlanOutput> {
        let e = scene.ego_now();
        let (x, y, yaw) = (e.x as f64, e.y as f64, e.yaw as f64);
        let v = (e.vx as f64).hypot(e.vy as f64);
        let pts: Vec<PlanPoint> = (0..=80)
            .map(|k| {
                let t = k as f64 * DT;
                PlanPoint {
                    t,
                    x: x + v * t * yaw.cos(),
                    y: y + v * t * yaw.sin(),
                    yaw,
                    v,
                    a: 0.0,
                    kappa: 0.0,
                }
            })
            .collect();
        Ok(PlanOutput::new(to_trajectory(&pts, header.scene_time_ns)))
    }
}
