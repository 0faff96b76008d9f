//! The closed loop: at 10 Hz build the scene, ask the planner, track its trajectory on the
//! bicycle model, move the other agents (log replay, or reactive), record everything.

use vigil_interfaces::{
    HISTORY, Header, SceneInput, SceneValidator, boxed_zeroed, time::ns_to_secs,
};

use crate::agent::{AgentState, EgoShape, EgoState};
use crate::log::Log;
use crate::planner::{Planner, WorldView};
use crate::reactive::Reactive;
use crate::scenario::{DT, Scenario, WARMUP_TICKS};
use crate::scene::{SceneSource, build_into, scene_time_ns};
use crate::tracker::{Tracker, from_trajectory};

/// How other agents move.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AgentMode {
    /// Replay the log (NR).
    NonReactive,
    /// Follow the logged path with IDM reacting to the ego (R).
    Reactive,
}

impl AgentMode {
    /// `nr` / `r`, as in reports.
    pub fn tag(self) -> &'static str {
        match self {
            AgentMode::NonReactive => "nr",
            AgentMode::Reactive => "r",
        }
    }
}

/// Everything a closed-loop run recorded.
#[derive(Debug, Clone)]
pub struct RunRecord {
    /// Ego states of ticks `0..=ticks`.
    pub ego: Vec<EgoState>,
    /// Agents of ticks `0..=ticks`, sorted by id.
    pub frames: Vec<Vec<AgentState>>,
    /// Planned ego paths every second, `(tick, xy)`, for plots.
    pub plans: Vec<(usize, Vec<[f32; 2]>)>,
    /// `events` bits of each tick's plan.
    pub events: Vec<u32>,
    /// The monitor's predictions every second.
    pub predictions: Vec<(usize, TickPredictions)>,
    /// The planner's candidates every second (the latest plan's), `(tick, candidates)`.
    pub candidates: Vec<(usize, Vec<crate::planner::Candidate>)>,
}

/// The monitor's predictions of one tick: `(agent id, xy)` per agent.
pub type TickPredictions = Vec<(u32, Vec<[f32; 2]>)>;

impl RunRecord {
    /// Mean displacement error of the recorded monitor predictions against what the agents
    /// then did in this run (their positions in `frames`), over every predicted step that the
    /// run covers; and the final displacement error at the horizon's end where the run reaches
    /// it. `None` without predictions.
    pub fn prediction_error(&self) -> Option<(f64, Option<f64>)> {
        let (mut ade, mut n) = (0.0, 0usize);
        let (mut fde, mut nf) = (0.0, 0usize);
        for (tick, preds) in &self.predictions {
            for (id, xy) in preds {
                let (mut sum, mut m) = (0.0, 0usize);
                for (t, p) in xy.iter().enumerate() {
                    let Some(f) = self.frames.get(tick + 1 + t) else {
                        break;
                    };
                    let Some(a) = f.iter().find(|a| a.id == *id) else {
                        break;
                    };
                    let d = ((a.x - p[0] as f64).powi(2) + (a.y - p[1] as f64).powi(2)).sqrt();
                    sum += d;
                    m += 1;
                    if t + 1 == xy.len() {
                        fde += d;
                        nf += 1;
                    }
                }
                if m > 0 {
                    ade += sum / m as f64;
                    n += 1;
                }
            }
        }
        (n > 0).then(|| (ade / n as f64, (nf > 0).then(|| fde / nf as f64)))
    }
}

/// A closed-loop run failed.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("scenario {scenario}, tick {tick}: planner `{planner}` failed: {source:#}")]
    Planner {
        scenario: String,
        tick: usize,
        planner: String,
        source: anyhow::Error,
    },
    #[error("scenario {scenario}, tick {tick}: the simulator built an invalid scene: {source}")]
    Scene {
        scenario: String,
        tick: usize,
        source: vigil_interfaces::SceneError,
    },
    #[error("scenario {scenario}, tick {tick}: the planner returned an empty trajectory")]
    EmptyTrajectory { scenario: String, tick: usize },
}

/// Options of a run.
#[derive(Debug, Clone, Copy)]
pub struct RunOptions {
    pub mode: AgentMode,
    /// Check every scene with `vigil_interfaces::validate_scene` (tests; cheap enough to keep on).
    pub validate: bool,
}

/// Run `scn` closed loop with `planner`; `seq` is the suite-wide tick counter of headers.
pub fn run(
    scn: &Scenario,
    log: &Log,
    planner: &mut dyn Planner,
    opts: RunOptions,
    seq: &mut u64,
) -> Result<RunRecord, SimError> {
    let shape = EgoShape {
        length: scn.ego.length,
        width: scn.ego.width,
        wheelbase: scn.ego.wheelbase,
    };
    let tracker = Tracker::new(shape);
    let w0 = WARMUP_TICKS;
    let mut ego_hist: Vec<EgoState> = log.ego[..=w0].to_vec();
    let mut frames: Vec<Vec<AgentState>> = log.frames[..=w0].to_vec();
    let mut reactive = (opts.mode == AgentMode::Reactive).then(|| Reactive::new(log, w0));
    if let Some(r) = &reactive {
        frames[w0] = r.states(log, w0);
    }
    planner
        .reset(scn, log)
        .map_err(|source| SimError::Planner {
            scenario: scn.name.clone(),
            tick: 0,
            planner: planner.name().into(),
            source,
        })?;
    let mut scene: Box<SceneInput> = boxed_zeroed();
    let mut validator = SceneValidator::new();
    let mut rec = RunRecord {
        ego: vec![],
        frames: vec![],
        plans: vec![],
        events: vec![],
        predictions: vec![],
        candidates: vec![],
    };
    for k in 0..=scn.ticks {
        let i = w0 + k;
        rec.ego.push(ego_hist[i]);
        rec.frames.push(frames[i].clone());
        if k == scn.ticks {
            break;
        }
        let start = (i + 1).saturating_sub(HISTORY);
        let refs: Vec<&[AgentState]> = frames[start..=i].iter().map(|f| f.as_slice()).collect();
        let src = SceneSource {
            scenario: scn,
            ego_hist: &ego_hist[start..=i],
            frames: &refs,
            obstacles: &scn.obstacles,
            time_ns: scene_time_ns(i),
        };
        build_into(&src, &mut scene);
        let header = Header::new(*seq, scene_time_ns(i));
        *seq += 1;
        if opts.validate {
            validator
                .check(&header, &scene)
                .map_err(|source| SimError::Scene {
                    scenario: scn.name.clone(),
                    tick: k,
                    source,
                })?;
        }
        let ego = ego_hist[i];
        let world = WorldView {
            scenario: scn,
            log,
            tick: k,
            time: Scenario::time(k as i64),
            ego: &ego,
            agents: &frames[i],
        };
        let out = planner
            .plan(&header, &scene, &world)
            .map_err(|source| SimError::Planner {
                scenario: scn.name.clone(),
                tick: k,
                planner: planner.name().into(),
                source,
            })?;
        let pts = from_trajectory(&out.trajectory);
        if pts.is_empty() {
            return Err(SimError::EmptyTrajectory {
                scenario: scn.name.clone(),
                tick: k,
            });
        }
        if k % 10 == 0 {
            rec.plans
                .push((k, pts.iter().map(|p| [p.x as f32, p.y as f32]).collect()));
        }
        rec.events.push(out.events);
        if k % 10 == 0 && !out.monitor_predictions.is_empty() {
            rec.predictions.push((k, out.monitor_predictions));
        }
        if k % 10 == 0 && !out.candidates.is_empty() {
            rec.candidates.push((k, out.candidates));
        }
        let t_rel = ns_to_secs(header.scene_time_ns - out.trajectory.t0_ns);
        let next = tracker.step(&ego, &pts, t_rel, DT);
        let next_frame = match &mut reactive {
            None => log.frames[i + 1].clone(),
            Some(r) => {
                r.step(log, i, &ego, &shape);
                r.states(log, i + 1)
            }
        };
        ego_hist.push(next);
        frames.push(next_frame);
    }
    Ok(rec)
}

/// The metrics of a closed-loop run `rec` of `scn`, against the expert's drive in `log`.
pub fn evaluate_run(scn: &Scenario, log: &Log, rec: &RunRecord) -> vigil_metric::ScenarioMetrics {
    let obstacles: Vec<crate::geom::Obb> = scn.obstacles.iter().map(|o| o.bbox).collect();
    vigil_metric::evaluate(&vigil_metric::MetricInput {
        road: &scn.net,
        shape: scn.ego_shape(),
        ego: &rec.ego,
        frames: &rec.frames,
        obstacles: &obstacles,
        expert: &log.ego[crate::scenario::WARMUP_TICKS..],
    })
}
