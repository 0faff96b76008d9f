//! A CommonRoad planning problem driven closed loop through the real service stack.
//!
//! `vigil run` is started under its own IPC prefix and driven in lockstep, as `vigil sim
//! --planner vigil` drives it: every 0.1 s tick the scene of the current scene time is built
//! from the file ([`crate::scene_into_at_time`]: recorded vehicles replayed, the ego's own
//! driven history), published, and the stack's `ActiveTrajectory` for that tick is tracked by
//! the simulator's tracker on its kinematic bicycle (`vigil_sim::tracker`) for one tick. The
//! run ends when the goal is reached, when the goal's time interval is over, or when the
//! recording ends (the replayed vehicles would vanish), whichever comes first.
//!
//! Besides the closed loop, every `prediction_every` ticks the network runs in-process on the
//! very scene the stack got, because the stack publishes only each SV's most confident mode
//! and minADE/minFDE need all `MODES`. Sampling starts once the recording has run for the
//! 2 s of history the network takes in ([`PREDICTION_WARMUP_NS`]): before that every SV's
//! history is cut short by the start of the recording, not by the SV, and both the network and
//! the constant-velocity yardstick would be judged on inputs no deployment would give them. Its most confident modes are checked against the stack's
//! `Plan` of the same tick (`StackCheck`), which shows the in-process features are built
//! the way the encoder builds them.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::Serialize;
use thiserror::Error;
use vigil_client::RunReport;
use vigil_client::{ClientError, StackClient, StackProcess};
use vigil_experiments::stack::StackSpec;
use vigil_interfaces::*;
use vigil_model::features::{Scratch, build_into};
use vigil_model::{Decoded, Model, Workspace};
use vigil_sim::tracker::{Tracker, from_trajectory};

use crate::eval::{self, Judged, PredictionError, Progress, Tick};
use crate::map::{GoalProbe, RouteError};
use crate::scenario::{Scenario, Task};
use crate::scene::EgoState;
use crate::scene::{
    BuildError, initial_history, obstacle_states_at_time, recorded_future_at_time,
    scene_into_at_time,
};
use crate::solution::{self, Solution};
use crate::xml::ReadError;

/// Recording time before the first prediction sample: the network's history, 2 s.
pub const PREDICTION_WARMUP_NS: i64 = (HISTORY as i64 - 1) * DT_NS;

/// Why a file could not be run. Every variant names the file.
#[derive(Debug, Error)]
pub enum ClosedLoopError {
    #[error("{file}: {source}")]
    Read { file: PathBuf, source: ReadError },
    #[error("{file}: {source}")]
    Route { file: PathBuf, source: RouteError },
    #[error("{file}: tick {tick}: {source}")]
    Scene {
        file: PathBuf,
        tick: usize,
        /// Boxed: the error names the field that is wrong, which makes it large.
        source: Box<BuildError>,
    },
    #[error("{file}: starting the stack under prefix {prefix}: {source}")]
    StackStart {
        file: PathBuf,
        prefix: String,
        source: ClientError,
    },
    #[error("{file}: tick {tick}: the stack failed: {source}")]
    Stack {
        file: PathBuf,
        tick: usize,
        source: ClientError,
    },
    #[error("{file}: tick {tick}: the stack answered with an empty trajectory")]
    EmptyTrajectory { file: PathBuf, tick: usize },
}

/// A file read and its task prepared: everything that can be wrong with the file itself is
/// found here, before a stack is started for it.
pub struct Prepared {
    pub file: PathBuf,
    pub scenario: Scenario,
    pub task: Task,
    /// The recorded vehicle that was the ego's own recording, removed
    /// ([`Scenario::remove_ego_twin`]).
    pub ego_twin: Option<u32>,
}

/// Reads `file` and prepares its first planning problem.
pub fn prepare(file: &Path) -> Result<Prepared, ClosedLoopError> {
    let mut scenario = Scenario::load(file).map_err(|source| ClosedLoopError::Read {
        file: file.to_path_buf(),
        source,
    })?;
    let task = scenario
        .first_task()
        .map_err(|source| ClosedLoopError::Route {
            file: file.to_path_buf(),
            source,
        })?;
    if scenario.time_step.header_wrong() {
        // Replayed at the data's step (see `crate::timestep`); worth saying once.
        tracing::warn!(file = %file.display(), "{}", scenario.time_step);
    }
    let ego_twin = scenario.remove_ego_twin(&task.problem);
    if let Some(id) = ego_twin {
        tracing::info!(file = %file.display(), "obstacle {id} is the ego's own recording: removed");
    }
    Ok(Prepared {
        file: file.to_path_buf(),
        scenario,
        task,
        ego_twin,
    })
}

/// How to run.
#[derive(Debug, Clone)]
pub struct Options {
    /// Ticks between open-loop prediction samples (10 = every second).
    pub prediction_every: usize,
    /// `SceneInput::episode` of the run.
    pub episode: u32,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            prediction_every: 10,
            episode: 0,
        }
    }
}

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stop {
    GoalReached,
    /// The last goal time interval is over.
    GoalTimeOver,
    /// No vehicle is recorded any more.
    RecordingEnded,
}

impl Stop {
    pub fn name(self) -> &'static str {
        match self {
            Stop::GoalReached => "goal",
            Stop::GoalTimeOver => "goal-time",
            Stop::RecordingEnded => "recording",
        }
    }
}

/// The in-process network's most confident SV modes against the stack's `Plan` of the same
/// scene: they agree when the features are built as the encoder builds them.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct StackCheck {
    /// Plans compared (sampled ticks on which the stack also planned).
    pub plans: usize,
    /// SV paths compared.
    pub paths: usize,
    /// SVs the stack predicted that the in-process run did not decode (should be 0).
    pub missing: usize,
    /// Largest distance between the two at any step, metres.
    pub max_deviation_m: f64,
}

/// Everything measured on one file.
#[derive(Debug, Clone, Serialize)]
pub struct FileReport {
    pub file: PathBuf,
    pub benchmark_id: String,
    pub planning_problem: u32,
    /// The recorded vehicle removed as the ego's own recording, if the file has one.
    pub ego_twin: Option<u32>,
    pub route: Vec<u32>,
    /// The file's effective time step, seconds.
    pub time_step_s: f64,
    /// The header's time step against the recorded motion ([`crate::TimeStepCheck`]).
    pub time_step_check: String,
    /// Ticks recorded, the initial state included.
    pub ticks: usize,
    pub duration_s: f64,
    pub stop: Stop,
    /// Goal, collisions, off-road, comfort, TTC (flattened into the JSON).
    #[serde(flatten)]
    pub judged: Judged,
    pub progress: Progress,
    /// Largest |longitudinal acceleration|, m/s².
    pub max_abs_accel: f64,
    /// `min_ttc_s` at least nuPlan's bound (`vigil_metric::TTC_BOUND`).
    pub ttc_within_bound: bool,
    pub prediction: PredictionError,
    pub stack_check: StackCheck,
    /// What the stack did (replans, fallbacks, deadline misses), from its answers.
    pub stack: RunReport,
    pub wall_s: f64,
    /// What was driven as a CommonRoad solution (at the file's time steps), for
    /// `--solutions`; not in the JSON, which has [`Self::trajectory`].
    #[serde(skip)]
    pub solution: Solution,
    /// The driven ego states, one per tick (for plots and for looking into a run).
    pub trajectory: Vec<EgoSample>,
}

/// The ego at one tick of the report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EgoSample {
    /// Seconds after the start.
    pub t: f64,
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    pub v: f64,
    pub a: f64,
}

/// The network run in-process, with every buffer allocated once.
pub struct Predictor<'m> {
    model: &'m Model,
    ws: Workspace,
    scratch: Scratch,
    input: Box<ModelInput>,
    features: Box<[f32; SNAPSHOT_FEATURES]>,
    decoded: Box<Decoded>,
}

impl<'m> Predictor<'m> {
    pub fn new(model: &'m Model) -> Self {
        Self {
            model,
            ws: Workspace::new(model),
            scratch: Scratch::new(model.features()),
            input: boxed_zeroed(),
            features: boxed_zeroed(),
            decoded: Decoded::boxed(),
        }
    }

    /// Features, backbone and MPP decoder on `scene`, as encoder and planner run them.
    pub fn run(&mut self, scene: &SceneInput) -> (&ModelInput, &Decoded) {
        build_into(scene, &mut self.input, &mut self.scratch);
        self.model
            .backbone(&self.input, &mut self.ws, &mut self.features);
        self.model
            .decode_mpp(&self.input, &self.features, &mut self.ws, &mut self.decoded);
        (&self.input, &self.decoded)
    }
}

/// A `vigil run` child in lockstep. Stopped when dropped.
struct Stack {
    client: StackClient,
    process: StackProcess,
    timeout: Duration,
}

impl Stack {
    fn start(spec: &StackSpec) -> Result<Self, ClientError> {
        let (process, client) = StackProcess::builder(&spec.exe)
            .config(&spec.config)
            .overrides(&spec.overrides)
            .prefix(&spec.prefix)
            .spawn_ready("commonroad")?;
        Ok(Self {
            client,
            process,
            timeout: spec.tick_timeout,
        })
    }
}

impl Drop for Stack {
    fn drop(&mut self) {
        self.process.stop(Duration::from_secs(10));
    }
}

/// The closed loop's vehicle: the simulator's tracker on CommonRoad vehicle 2's kinematic
/// single-track model (states at the vehicle's centre, the rear axle `rear_axle` behind it;
/// vehicle 2's steering rate and power limit), so what it drives passes the drivability
/// checker's KS feasibility test.
pub fn tracker_for(ego: &crate::EgoShape) -> Tracker {
    let mut t = Tracker::new(vigil_sim::agent::EgoShape {
        length: ego.length,
        width: ego.width,
        wheelbase: ego.wheelbase,
    });
    t.rear_axle_offset = ego.rear_axle;
    t.limits.max_steer = t.limits.max_steer.min(ego.max_steer);
    // 2 % inside the model's bounds: the checker's optimiser fails on a transition that
    // needs an input exactly at its bound (seen at 0.4 rad/s on a 0.2 s MONA scene).
    t.limits.max_steer_rate = ego.max_steer_rate * LIMIT_MARGIN;
    t.limits.power_limit = ego.power_limit * LIMIT_MARGIN;
    t.limits.friction = ego.max_accel * LIMIT_MARGIN;
    t
}

/// The share of vehicle 2's steering-rate and power limits the tracker uses.
pub const LIMIT_MARGIN: f64 = 0.98;

/// Whether scene time `t_ns` is one of the file's time steps: CommonRoad judges a goal at its
/// steps only, and a 0.1 s tick between two 0.2 s steps is none.
fn on_step(scn: &Scenario, t_ns: i64) -> bool {
    let q = t_ns as f64 * 1e-9 / scn.dt();
    (q - q.round()).abs() < 1e-6
}

/// The time step of the file that is in effect at scene time `t_ns` (a step's state holds
/// until the next step).
fn step_at(scn: &Scenario, t_ns: i64) -> u32 {
    (t_ns as f64 * 1e-9 / scn.dt() + 1e-6)
        .floor()
        .clamp(0.0, u32::MAX as f64) as u32
}

/// Runs a prepared file closed loop through a stack started from `spec`, with `model` (the
/// stack's model) in-process for the prediction error.
pub fn run(
    p: &Prepared,
    spec: &StackSpec,
    model: &Model,
    opts: &Options,
) -> Result<FileReport, ClosedLoopError> {
    let _span = tracing::info_span!("commonroad", file = %p.file.display()).entered();
    let wall = Instant::now();
    let (scn, task) = (&p.scenario, &p.task);
    let file = || p.file.clone();
    let t0 = scn.time_ns(task.problem.initial.step as usize);
    let goal_end = task
        .problem
        .goals
        .iter()
        .map(|g| g.time.end)
        .max()
        .unwrap_or(0);
    let t_goal_end = scn.time_ns(goal_end as usize);
    let t_rec_end = scn.time_ns(scn.last_step() as usize);
    // A file whose only vehicle was the ego's twin has no recording to run out of.
    let no_recording = scn.file.dynamic_obstacles.is_empty();
    let (t_end, end_reason) = if t_goal_end <= t_rec_end || no_recording {
        (t_goal_end, Stop::GoalTimeOver)
    } else {
        (t_rec_end, Stop::RecordingEnded)
    };

    let stack = Stack::start(spec).map_err(|source| ClosedLoopError::StackStart {
        file: file(),
        prefix: spec.prefix.clone(),
        source,
    })?;
    tracing::debug!(prefix = %spec.prefix, "stack ready");
    let tracker = tracker_for(&task.ego);
    let statics = eval::static_obstacles(scn);
    let mut predictor = Predictor::new(model);
    let mut hist = initial_history(&task.problem);
    let mut scene: Box<SceneInput> = boxed_zeroed();
    let mut ticks: Vec<Tick> = vec![];
    let mut commands: Vec<(f64, f64)> = vec![];
    let mut prediction = PredictionError::default();
    let mut check = StackCheck::default();
    // The sampled tick's most confident SV paths, by index into `scene.agents`, until the
    // stack's plan of that tick arrives.
    let mut pending: Option<(u64, Vec<SvPath>)> = None;
    let mut report = RunReport::default();
    let mut goal_reached_s = None;
    let every = opts.prediction_every.max(1);
    let recording_start = scn
        .file
        .dynamic_obstacles
        .iter()
        .map(|o| o.first_step())
        .min()
        .unwrap_or(0);
    let first_sample = scn.time_ns(recording_start as usize) + PREDICTION_WARMUP_NS;

    let stop = loop {
        let k = ticks.len();
        let t = t0 + k as i64 * DT_NS;
        let ego = *hist.last().expect("the history starts non-empty");
        let mut others = obstacle_states_at_time(scn, t);
        others.extend_from_slice(&statics);
        ticks.push(Tick {
            t_ns: t,
            ego,
            others,
        });
        let probe = GoalProbe {
            position: [ego.x, ego.y],
            orientation: ego.yaw,
            velocity: ego.v,
            step: step_at(scn, t),
        };
        // From the first step driven on: a solution of one state is none (the CommonRoad
        // tools need a transition to check), and a start inside the goal is not a drive.
        if k > 0 && on_step(scn, t) && scn.map.goal_reached(&task.problem, &probe) {
            goal_reached_s = Some((t - t0) as f64 * 1e-9);
            break Stop::GoalReached;
        }
        if t + DT_NS > t_end {
            break end_reason;
        }

        scene_into_at_time(scn, task, t, &hist, opts.episode, &mut scene).map_err(|source| {
            ClosedLoopError::Scene {
                file: file(),
                tick: k,
                source: Box::new(source),
            }
        })?;
        let header = Header::new(k as u64, t);
        if k.is_multiple_of(every) && t >= first_sample {
            let (input, decoded) = predictor.run(&scene);
            let futures = recorded_future_at_time(scn, t, HORIZON);
            prediction.add(&eval::sv_errors(input, decoded, &futures));
            let mut best = Vec::with_capacity(input.num_agents as usize);
            for slot in 1..input.num_agents as usize {
                let mut path = [[0.0f32; 2]; HORIZON];
                decoded.scene_path(input, slot, decoded.best_mode(slot), &mut path);
                best.push((input.agent_index[slot], path));
            }
            pending = Some((header.seq, best));
        }

        let stack_err = |source| ClosedLoopError::Stack {
            file: file(),
            tick: k,
            source,
        };
        let answer = stack
            .client
            .step(&header, &scene, stack.timeout)
            .map_err(stack_err)?;
        let active = *answer.payload();
        drop(answer);
        report.observe(&active);
        stack
            .client
            .drain_plans(|plan| {
                if let Some((_, paths)) = pending
                    .as_ref()
                    .filter(|(seq, _)| plan.snapshot_seq == *seq)
                {
                    compare(plan, paths, &mut check);
                }
            })
            .map_err(stack_err)?;
        stack.client.drain_verdicts(|_| {}).map_err(stack_err)?;

        let pts = from_trajectory(&active.trajectory);
        if pts.is_empty() {
            return Err(ClosedLoopError::EmptyTrajectory {
                file: file(),
                tick: k,
            });
        }
        let t_rel = time::ns_to_secs(header.scene_time_ns - active.trajectory.t0_ns);
        // The command is held over each of the file's steps (a tick inside a 0.2 s step
        // keeps the one from its start): CommonRoad's KS model holds its inputs over a step,
        // and a drive that changes them between two steps is one it cannot reproduce.
        let (a, steer) = match commands.last() {
            Some(&held) if !on_step(scn, t) && scn.dt() > eval::DT_S + 1e-9 => held,
            _ => tracker.control(&ego, &pts, t_rel),
        };
        commands.push((a, steer));
        hist.push(tracker.integrate(&ego, a, steer, eval::DT_S));
    };
    drop(stack);
    let wall_s = wall.elapsed().as_secs_f64();
    let driven: Vec<EgoState> = ticks.iter().map(|t| t.ego).collect();
    let solution = Solution {
        vehicle: solution::VEHICLE.into(),
        cost: solution::COST.into(),
        scenario_id: scn.name().to_string(),
        version: scn.file.header.version.clone(),
        planning_problem: task.problem.id,
        computation_time_s: Some(wall_s),
        states: solution::sample(
            &driven,
            &commands,
            &tracker,
            task.problem.initial.step,
            scn.dt(),
        ),
    };

    let judged = eval::judge(&scn.map, &ticks, &task.ego, goal_reached_s);
    let (comfort, min_ttc_s) = (judged.comfort, judged.min_ttc_s);
    let r = FileReport {
        file: p.file.clone(),
        benchmark_id: scn.name().to_string(),
        planning_problem: task.problem.id,
        ego_twin: p.ego_twin,
        route: task.route.lanes.clone(),
        time_step_s: scn.dt(),
        time_step_check: scn.time_step.to_string(),
        ticks: ticks.len(),
        duration_s: (ticks.len().saturating_sub(1)) as f64 * eval::DT_S,
        stop,
        judged,
        progress: eval::progress(&scn.map, &task.route, &ticks),
        max_abs_accel: comfort.max_lon_accel.abs().max(comfort.min_lon_accel.abs()),
        ttc_within_bound: min_ttc_s.is_none_or(|t| t >= vigil_metric::TTC_BOUND),
        prediction,
        stack_check: check,
        stack: report,
        wall_s,
        solution,
        trajectory: ticks
            .iter()
            .map(|t| EgoSample {
                t: (t.t_ns - t0) as f64 * 1e-9,
                x: t.ego.x,
                y: t.ego.y,
                yaw: t.ego.yaw,
                v: t.ego.v,
                a: t.ego.a,
            })
            .collect(),
    };
    tracing::info!(
        ticks = r.ticks,
        stop = r.stop.name(),
        collision = r.judged.collision,
        offroad = r.judged.offroad.offroad,
        min_ade = ?r.prediction.min_ade_m,
        "closed loop done in {:.1} s",
        r.wall_s
    );
    Ok(r)
}

/// An SV's most confident predicted path, by its index into `scene.agents`.
type SvPath = (i32, [[f32; 2]; HORIZON]);

/// Compares the stack's plan predictions with the in-process most confident paths.
fn compare(plan: &Plan, paths: &[SvPath], check: &mut StackCheck) {
    check.plans += 1;
    let n = (plan.predictions.num_agents as usize).min(MAX_SV);
    for j in 0..n {
        let idx = plan.predictions.agent_index[j];
        let Some((_, mine)) = paths.iter().find(|(i, _)| *i == idx) else {
            check.missing += 1;
            continue;
        };
        check.paths += 1;
        for (a, b) in plan.predictions.xy[j].iter().zip(mine) {
            let d = ((a[0] - b[0]) as f64).hypot((a[1] - b[1]) as f64);
            check.max_deviation_m = check.max_deviation_m.max(d);
        }
    }
}
