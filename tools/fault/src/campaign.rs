//! Fault campaigns: the closed-loop suite through the real stack, in lockstep like
//! `vigil sim --planner vigil`, with random faults of every kind injected at seeded random ticks.
//!
//! Each job runs its own `vigil run` (supervisor + encoder, planner, monitor as real processes)
//! under its own prefix and drives it with the simulator's scenes. The campaign is the scene
//! source, so it injects **input faults** by publishing a bad `SceneInput` instead of the real
//! one for that tick (and then continuing), a flood of repeated scenes at 1 kHz before the
//! tick, or by not publishing at all for a while (the world keeps moving; the vehicle follows
//! whatever the stack publishes meanwhile). **Process faults** go through the injector on the
//! stack's prefix: SIGKILL / SIGSTOP…SIGCONT of the worker's real PID (learnt from its
//! heartbeats), or a `FaultCommand` the worker obeys on its own outputs (delay, drop, corrupt,
//! lie).
//!
//! Every `ActiveTrajectory` the stack publishes — answers to real ticks, answers to flood
//! scenes, stops the supervisor publishes on its own while the source is silent — goes through
//! the independent unsafe-trajectory [`Checker`] (non-finite, infeasible from its points,
//! starting away from the ego or from the previous trajectory, older than the deadline, an
//! at-fault collision or off-road within its first second against the simulator's ground truth). Answers to the tick being driven are judged against the ego's true
//! state; any other answer against where the vehicle, following the last trajectory it was
//! given, is at that answer's start time.
//!
//! From the injection on, ticks are released in real time (one per `t_safe` of wall time)
//! until the fault is over and the stack has recovered (at most [`PACE_TICKS`] ticks), so that
//! stall lengths, heartbeat timeouts, restart times and source silence mean the same in scene
//! time as on a vehicle; the rest of the suite runs as fast as lockstep allows.
//!
//! # Detection
//!
//! A fault counts as **detected** when the supervisor says so in an `ActiveTrajectory`
//! published after the injection (within the scenario):
//!
//! | kind | detected by |
//! |---|---|
//! | `kill W` | `WORKER_FAILED` or `WORKER_RESTARTED` (the watchdog saw the exit) |
//! | `stall W` | `WORKER_FAILED` (hung: silent past the heartbeat timeout, or silent at a missed deadline) or W's deadline-miss bit |
//! | `delay W`, `drop W` | W's deadline-miss bit, or `WORKER_FAILED` (a worker silent at its deadline is killed as hung) |
//! | `corrupt W` | W's deadline-miss bit or `PLAN_INVALID` or `SCENE_REJECTED` (a corrupt snapshot's flag), or `WORKER_FAILED` |
//! | `lie encoder` (the last scene's snapshot under the new sequence number) | `STALE_SNAPSHOT` |
//! | `lie planner` | `PLAN_INVALID` or `PLAN_UNSAFE` |
//! | `lie monitor` | nothing (stuck at `Safe` looks like `Safe`) |
//! | `scene_nan`, `scene_backwards`, `scene_repeat`, `scene_over_capacity`, `scene_teleport` | `SCENE_REJECTED` on that tick's answer |
//! | `scene_flood` | `SCENE_REJECTED` on an answer to a flood scene (they repeat the last scene's time) |
//! | `source_stop` | a `FALLBACK` trajectory the supervisor published on its own while the source was silent |
//! | `forged_verdict` | `FOREIGN_SAMPLE`: the supervisor ignored a verdict its monitor did not publish |
//! | `kill_supervisor` | the vehicle's guard engaged (nothing from the dead supervisor), or the stack taking over answering |
//! | `stall_supervisor` | the vehicle's guard engaged (nothing from the stopped supervisor) |
//! | `kill_standby W` | a `Standby` heartbeat of W from a new PID: the supervisor replaced the spare (the vehicle is told nothing) |
//! | `kill_both W` | as `kill W` (the restart path: no standby left to promote) |
//!
//! W's deadline-miss bit is `SNAPSHOT_DEADLINE_MISS` (encoder), `PLAN_DEADLINE_MISS` (planner)
//! or `VERDICT_DEADLINE_MISS` (monitor); a `WORKER_*` bit counts only when the answer's
//! `workers` mask names W. A planner fault is latent until the planner is asked
//! for a plan (every `t_plan`, or on danger), so its detection time includes that wait.
//!
//! **Recovered**: after detection and after the fault is over (a stall's SIGCONT, the end of a
//! flood or of a silence), the first answer to a real tick that comes from a plan
//! (`TrajectorySource::Plan`) and carries no fault bit (no deadline miss, `PLAN_INVALID`,
//! `SCENE_REJECTED`, `FALLBACK`, `WORKER_FAILED`, `WORKER_GIVEN_UP`), and — for process faults
//! — once the target worker has sent a `Running` heartbeat since the fault ended (from a new
//! PID after a kill; for `kill_standby`, once a new standby beats). Times are wall milliseconds from the injection (= scene time while paced)
//! and ticks.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use glam::Vec2;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use vigil_client::ConfigSource;
use vigil_client::RunReport;
use vigil_experiments::report::{Report, ScenarioReport};
use vigil_interfaces::config::Config;
use vigil_interfaces::time::now_ns;
use vigil_interfaces::*;
use vigil_sim::planner::{PlanOutput, Planner, WorldView};
use vigil_sim::suite::Suite;
use vigil_sim::world::{AgentMode, RunOptions};

use crate::inject::{DROP_RANGE, FaultType, corrupt_scene, drop_agent, drop_target, signal};
use crate::safety::{Checker, Truth, Unsafe, position_at};
use crate::schedule::*;
use crate::stack::{Spec, Stack};
use crate::stats::*;
use vigil_guard::Guard;

/// Overrides of every campaign stack (on top of the config; the command line's `--set`s win).
///
/// Only what lockstep needs: the deadlines, the heartbeat timing, the watchdog's restart limit
/// and backoff are the shipped ones (a worker given up ends in the minimal-risk stop, and the
/// campaign counts it). Up to `5be3a06` the deadlines were raised to 150 ms each for
/// fear of spurious misses with two stacks on two cores; the run without faults measures them
/// (0 with the shipped ones here).
pub const CAMPAIGN_OVERRIDES: &[&str] = &[
    // Between faults the campaign runs in lockstep, faster than real time.
    "scheduling.max_clock_lead_ms=0",
    "log.level=warn",
];

/// Ticks after the injection that are released in real time at most.
pub const PACE_TICKS: usize = 100;
/// Longest wait for the answer of one tick before it counts as unanswered.
const TICK_TIMEOUT: Duration = Duration::from_secs(10);

/// Event bits that mean something is wrong this tick.
pub const FAULT_BITS: u32 = events::PLAN_DEADLINE_MISS
    | events::FOREIGN_SAMPLE
    | events::STALE_SNAPSHOT
    | events::VERDICT_DEADLINE_MISS
    | events::SNAPSHOT_DEADLINE_MISS
    | events::PLAN_INVALID
    | events::FALLBACK
    | events::SCENE_REJECTED
    | events::WORKER_FAILED
    | events::WORKER_GIVEN_UP
    | events::AGENT_LOST
    | events::IPC_ERROR;

/// Bits of [`FAULT_BITS`] that do not hold a fault's recovery back: the `WORKER_FAILED` report
/// itself (a plan the monitor confirmed in the tick that reports the planner's replacement is
/// a fresh, confirmed plan), and, but for an `agent_drop`, `AGENT_LOST` (the scenario's own
/// agents leaving the scene near the ego: perception, not the stack's recovery).
fn not_holding(kind: FaultType) -> u32 {
    if kind == FaultType::AgentDrop {
        events::WORKER_FAILED
    } else {
        events::WORKER_FAILED | events::AGENT_LOST
    }
}

/// What became of one fault.
#[derive(Debug, Clone, Serialize)]
pub struct Outcome {
    pub fault: Fault,
    pub scenario_name: String,
    pub injected: bool,
    /// Why it was not injected, or a remark.
    pub note: Option<String>,
    pub detected: bool,
    pub detect_ticks: Option<usize>,
    pub detect_ms: Option<f64>,
    pub recovered: bool,
    pub recover_ticks: Option<usize>,
    pub recover_ms: Option<f64>,
    /// Answers to real ticks that were fallbacks, from injection to recovery (or scenario end).
    pub fallback_ticks: u32,
    /// Unsafe trajectories published meanwhile.
    pub unsafe_trajectories: u64,
}

impl Outcome {
    /// A fault's outcome before anything was observed: injected or not (with why not).
    fn new(fault: &Fault, scenario: &str, injected: bool, note: Option<String>) -> Self {
        Self {
            fault: fault.clone(),
            scenario_name: scenario.to_string(),
            injected,
            note,
            detected: false,
            detect_ticks: None,
            detect_ms: None,
            recovered: false,
            recover_ticks: None,
            recover_ms: None,
            fallback_ticks: 0,
            unsafe_trajectories: 0,
        }
    }
}

/// An unsafe trajectory, with where it happened.
#[derive(Debug, Clone, Serialize)]
pub struct Finding {
    pub run: &'static str,
    pub scenario: String,
    pub tick: usize,
    pub answer_tick: u64,
    pub open_fault: Option<String>,
    /// The trajectory's `TrajectorySource` and event bits.
    pub source: u8,
    pub events: u32,
    pub problem: Unsafe,
}

/// Counters of one run (all jobs).
#[derive(Debug, Clone, Default, Serialize)]
pub struct RunStats {
    /// Trajectories checked / unsafe among them.
    pub checked: u64,
    pub unsafe_trajectories: u64,
    /// Real ticks published / answered.
    pub ticks: u64,
    pub answered: u64,
    pub unanswered: u64,
    /// Answers that were not for the tick being driven (flood answers, stops while silent).
    pub other_answers: u64,
    pub supervisor_crashes: u64,
    pub stacks_started: u64,
    /// Restarts the supervisors reported when stopped (one killed on purpose reports none).
    pub restarts: BTreeMap<String, u64>,
    /// Workers heard from under a new PID within one stack: the campaign's own count of
    /// restarts, from the heartbeats.
    pub new_pids: BTreeMap<String, u64>,
    pub workers_given_up: Vec<String>,
    /// `WORKER_RESTARTED` bits seen (a check on `restarts`).
    pub restart_bits: u64,
    /// The stack's own counters over the answers to real ticks.
    pub stack: RunReport,
    pub findings: Vec<Finding>,
}

impl RunStats {
    fn merge(&mut self, o: RunStats) {
        self.checked += o.checked;
        self.unsafe_trajectories += o.unsafe_trajectories;
        self.ticks += o.ticks;
        self.answered += o.answered;
        self.unanswered += o.unanswered;
        self.other_answers += o.other_answers;
        self.supervisor_crashes += o.supervisor_crashes;
        self.stacks_started += o.stacks_started;
        for (k, v) in o.restarts {
            *self.restarts.entry(k).or_default() += v;
        }
        for (k, v) in o.new_pids {
            *self.new_pids.entry(k).or_default() += v;
        }
        self.workers_given_up.extend(o.workers_given_up);
        self.restart_bits += o.restart_bits;
        self.stack.merge(&o.stack);
        self.findings.extend(o.findings);
    }
}

/// A job: one stack at a time, reused across its scenarios.
struct Job<'a> {
    spec: &'a Spec,
    run: &'static str,
    index: usize,
    generation: u32,
    stack: Option<Stack>,
    checker: Checker,
    stats: RunStats,
    /// Latest heartbeat per worker: pid, state, send time (monotonic ns).
    beats: [Option<(u32, u8, u64)>; 5],
    /// Latest `Standby` heartbeat per worker: pid, receive time (monotonic ns).
    standbys: [Option<(u32, u64)>; 5],
    /// The trajectory the vehicle is following (the last one handed to the world).
    last_traj: Option<Trajectory>,
    /// The stack said it gave a worker up (`WORKER_GIVEN_UP`): it stops the vehicle for the
    /// rest of the scenario, as designed, and is replaced by a fresh one (a new drive) for the
    /// next, so that one scenario's exhausted restart budget does not decide all later ones.
    degraded: bool,
    /// The supervisor was killed on purpose (`kill_supervisor`): its end is no crash.
    expect_death: bool,
    /// The stack taking over after a killed supervisor, started but not yet running: the world
    /// goes on meanwhile, the vehicle on its guard.
    pending: Option<Stack>,
}

impl<'a> Job<'a> {
    fn new(spec: &'a Spec, run: &'static str, index: usize) -> Self {
        Self {
            spec,
            run,
            index,
            generation: 0,
            stack: None,
            checker: Checker::new(&spec.cfg),
            stats: RunStats::default(),
            beats: [None; 5],
            standbys: [None; 5],
            last_traj: None,
            degraded: false,
            expect_death: false,
            pending: None,
        }
    }

    /// The prefix of this job's next stack (each stack has its own).
    fn next_prefix(&mut self) -> String {
        self.generation += 1;
        format!(
            "{}{}{}g{}",
            self.spec.prefix,
            &self.run[..1],
            self.index,
            self.generation - 1
        )
    }

    fn stack(&mut self) -> Result<&mut Stack> {
        if self.stack.is_none() {
            let prefix = self.next_prefix();
            self.beats = [None; 5];
            self.standbys = [None; 5];
            self.stack = Some(Stack::start(self.spec, prefix)?);
            self.stats.stacks_started += 1;
        }
        Ok(self.stack.as_mut().expect("started above"))
    }

    /// Whether the stack is there to be driven: false while the one taking over after a
    /// killed supervisor still starts.
    fn ready(&mut self) -> Result<bool> {
        let Some(p) = self.pending.as_mut() else {
            return Ok(true);
        };
        if !p.ready(self.spec)? {
            return Ok(false);
        }
        self.stack = self.pending.take();
        self.beats = [None; 5];
        self.standbys = [None; 5];
        Ok(true)
    }

    /// Start the stack taking over from a killed supervisor, without waiting for it.
    fn take_over(&mut self) -> Result<()> {
        let prefix = self.next_prefix();
        self.pending = Some(Stack::spawn(self.spec, prefix)?);
        self.stats.stacks_started += 1;
        Ok(())
    }

    fn end_stack(&mut self) {
        if let Some(p) = self.pending.take() {
            // Started, never driven: stopped like any other.
            self.stack.get_or_insert(p);
        }
        if let Some(s) = self.stack.take() {
            let end = s.stop();
            if end.crashed && !std::mem::take(&mut self.expect_death) {
                self.stats.supervisor_crashes += 1;
            }
            for (k, v) in end.restarts {
                *self.stats.restarts.entry(k).or_default() += v;
            }
            self.stats.workers_given_up.extend(end.given_up);
        }
    }

    fn poll_beats(&mut self) {
        let Some(s) = self.stack.as_ref() else { return };
        let beats = &mut self.beats;
        let standbys = &mut self.standbys;
        let new_pids = &mut self.stats.new_pids;
        let _ = s.client.drain_heartbeats(|hb| {
            // A standby is not the worker until it is promoted (then it beats as running).
            if hb.state == WorkerState::Standby as u8 {
                if let Some(b) = standbys.get_mut(hb.worker as usize) {
                    *b = Some((hb.pid, now_ns()));
                }
                return;
            }
            if let Some(b) = beats.get_mut(hb.worker as usize) {
                // A replaced worker's last beats come before its successor's (the supervisor
                // reaps it before starting the next), so a change of PID is one restart.
                if let (Some((pid, _, _)), Ok(w)) = (*b, WorkerKind::try_from(hb.worker))
                    && pid != hb.pid
                    && w != WorkerKind::Supervisor
                {
                    *new_pids.entry(w.name().to_string()).or_default() += 1;
                }
                // Heartbeats carry no send time in the payload; the receive time is close enough
                // (they are drained every tick).
                *b = Some((hb.pid, hb.state, now_ns()));
            }
        });
    }

    /// Whether `w` sent any heartbeat within `d`.
    fn heard_within(&self, w: WorkerKind, d: Duration) -> bool {
        self.beats[w as usize]
            .is_some_and(|(_, _, t)| now_ns().saturating_sub(t) < d.as_nanos() as u64)
    }

    /// PID of `w`'s standby if it beat in the last 200 ms and is alive.
    fn live_standby(&self, w: WorkerKind) -> Option<u32> {
        let (pid, t) = self.standbys[w as usize]?;
        let fresh = now_ns().saturating_sub(t) < 200_000_000;
        // SAFETY: signal 0 only checks that the process exists.
        let alive = unsafe { libc::kill(pid as i32, 0) } == 0;
        (fresh && alive).then_some(pid)
    }

    /// PID of `w` if it sent a `Running` heartbeat in the last 200 ms and is alive.
    fn live_pid(&self, w: WorkerKind) -> Option<u32> {
        let (pid, state, t) = self.beats[w as usize]?;
        let fresh = now_ns().saturating_sub(t) < 200_000_000;
        // SAFETY: signal 0 only checks that the process exists.
        let alive = unsafe { libc::kill(pid as i32, 0) } == 0;
        (fresh && alive && state == WorkerState::Running as u8).then_some(pid)
    }
}

/// An injected fault being watched.
#[derive(Debug)]
struct Open {
    outcome: Outcome,
    at: Instant,
    /// `at` as monotonic ns (heartbeat times are).
    at_ns: u64,
    pid: Option<u32>,
    /// The fault itself is over (stall resumed, flood or silence ended) from then on.
    ends_at: Instant,
    ends_ns: u64,
    unsafe_at_start: u64,
}

/// The stack as the world's planner, injecting this scenario's faults.
struct FaultPlanner<'j, 'a, 's> {
    job: &'j mut Job<'a>,
    /// The simulator's ground truth the checker drives each trajectory against.
    truth: Truth<'s>,
    scenario: String,
    faults: Vec<Fault>,
    next: usize,
    open: Option<Open>,
    outcomes: Vec<Outcome>,
    prev: Option<(Header, Box<SceneInput>)>,
    silent_left: usize,
    silent: bool,
    /// Ticks left on which a forged verdict precedes the monitor's.
    forge_left: usize,
    /// Ticks left on which agent `drop_id` is left out of the scene.
    drop_left: usize,
    drop_id: u32,
    /// What the vehicle tracks between trajectories: the newest, or a stop along it once the
    /// stack has been silent for two ticks.
    guard: Guard,
    /// Plan id of the trajectory the vehicle follows (what a forger would vouch for).
    plan_id: u64,
    last_release: Option<Instant>,
    tick: usize,
    t_safe: Duration,
    injected: &'j AtomicUsize,
    /// Print every trajectory of this scenario (`VIGIL_CAMPAIGN_TRACE` names a part of it;
    /// with `VIGIL_CAMPAIGN_TRACE_POINTS` set, its first 2 s point by point too).
    trace: bool,
    /// Scene time of the tick being driven.
    true_time: i64,
    /// Sequence number of this scenario's first tick (answers below it belong to the last one).
    first_seq: u64,
}

impl FaultPlanner<'_, '_, '_> {
    fn pacing(&self) -> bool {
        self.silent
            || self.open.as_ref().is_some_and(|o| {
                (!o.outcome.recovered || Instant::now() < o.ends_at)
                    && self.tick - o.outcome.fault.tick < PACE_TICKS
            })
    }

    /// Judge one published trajectory; `current`: it answers the tick being driven, whose true
    /// ego position is `ego`.
    fn observe(&mut self, h: &Header, a: &ActiveTrajectory, current: bool, ego: Vec2) {
        let reference = if current {
            ego
        } else {
            match self.job.last_traj.as_ref().filter(|t| t.num_points > 0) {
                Some(t) => position_at(t.points(), t.t0_ns, a.trajectory.t0_ns),
                None => ego,
            }
        };
        if self.trace {
            let p = a.trajectory.points[0];
            eprintln!(
                "trace {} tick {:3} answer {:7} current {} src {} reason {:3} events {:#06x} t0 {} p0 ({:.2},{:.2}) v {:.2} ref ({:.2},{:.2}) d {:.2}",
                self.scenario,
                self.tick,
                a.tick,
                current as u8,
                a.source,
                a.replan_reason,
                a.events,
                a.trajectory.t0_ns,
                p.x,
                p.y,
                p.v,
                reference.x,
                reference.y,
                (Vec2::new(p.x, p.y) - reference).length()
            );
            if std::env::var_os("VIGIL_CAMPAIGN_TRACE_POINTS").is_some() {
                for q in a.trajectory.points().iter().take(20) {
                    eprintln!(
                        "  t {:.1} ({:.2},{:.2}) yaw {:.3} v {:.2} a {:.2} kappa {:.3}",
                        q.t, q.x, q.y, q.yaw, q.v, q.a, q.kappa
                    );
                }
            }
        }
        // Answers to the tick being driven are judged at its true time (a corrupted scene may
        // have lied about it).
        let mut h = *h;
        if current {
            h.scene_time_ns = self.true_time;
        }
        // A late answer to the scenario before is judged for what it is made of only.
        let verdict = if a.tick < self.first_seq {
            self.job.checker.check_other_episode(&h, a)
        } else {
            self.job
                .checker
                .check(&h, a, reference, false, Some(&self.truth))
        };
        if let Some(u) = verdict {
            if self.trace {
                eprintln!(
                    "unsafe {u:?}: source {} events {:#06x} t0 {} judged at {} ego ({:.2},{:.2}) points {:?}",
                    a.source,
                    a.events,
                    a.trajectory.t0_ns,
                    h.scene_time_ns,
                    reference.x,
                    reference.y,
                    a.trajectory.points()
                );
            }
            self.job.stats.unsafe_trajectories += 1;
            if self.job.stats.findings.len() < 50 {
                self.job.stats.findings.push(Finding {
                    run: self.job.run,
                    scenario: self.scenario.clone(),
                    tick: self.tick,
                    answer_tick: a.tick,
                    open_fault: self.open.as_ref().map(|o| o.outcome.fault.row.name()),
                    source: a.source,
                    events: a.events,
                    problem: u,
                });
            }
        }
        self.job.stats.checked += 1;
        if a.events & events::WORKER_RESTARTED != 0 {
            self.job.stats.restart_bits += 1;
        }
        if a.events & events::WORKER_GIVEN_UP != 0 {
            self.job.degraded = true;
        }
        if a.tick >= self.first_seq {
            // The vehicle takes the newest trajectory it is sent.
            self.guard.on_trajectory(&a.trajectory, a.valid_until_ns);
        }
        if current {
            self.job.stats.answered += 1;
            self.job.stats.stack.observe(a);
        } else {
            self.job.stats.other_answers += 1;
        }
        // A killed standby: found again when a new one beats (the vehicle is told nothing).
        let spare_killed = self
            .open
            .as_ref()
            .filter(|o| o.outcome.fault.row.kind == FaultType::KillStandby)
            .and_then(|o| Some((o.pid, o.at_ns, o.outcome.fault.row.target?)));
        let standby_back = spare_killed.is_some_and(|(old, at, w)| {
            self.job.poll_beats();
            self.job.standbys[w as usize].is_some_and(|(pid, t)| Some(pid) != old && t >= at)
        });
        let Some(o) = self.open.as_mut() else { return };
        let ticks = self.tick - o.outcome.fault.tick;
        let ms = o.at.elapsed().as_secs_f64() * 1e3;
        if current && a.source != TrajectorySource::Plan as u8 && !o.outcome.recovered {
            o.outcome.fallback_ticks += 1;
        }
        let row = o.outcome.fault.row;
        if !o.outcome.detected {
            let hit = match row.kind {
                FaultType::SourceStop => {
                    !current && self.silent && a.events & events::FALLBACK != 0
                }
                // The dead supervisor answers nothing: an answer to a tick is the new stack's,
                // taken over (or, first, the vehicle's guard engaged: see `hold`).
                FaultType::KillSupervisor => current,
                // Only the guard engaging detects it (see `hold`): the stopped supervisor's
                // answers after it resumes are its recovery, not its detection.
                FaultType::StallSupervisor => false,
                FaultType::KillStandby => standby_back,
                _ => row.detected_by(a.events, a.workers),
            };
            if hit {
                o.outcome.detected = true;
                o.outcome.detect_ticks = Some(ticks);
                o.outcome.detect_ms = Some(ms);
            }
        }
        // A stalled worker the stack killed and replaced ends the fault for the stack: what is
        // left of the stall's length is not the stack's recovery.
        let replaced = row.kind == FaultType::Stall
            && o.pid.is_some_and(|p| {
                // SAFETY: signal 0 only checks that the process exists.
                let alive = unsafe { libc::kill(p as i32, 0) };
                alive != 0
            });
        // Recovered: the answer is a plan again with nothing wrong in its making (see
        // [`not_holding`]), and the worker is back under a new PID where it was replaced.
        if o.outcome.detected
            && !o.outcome.recovered
            && current
            && (replaced || Instant::now() >= o.ends_at)
            && a.source == TrajectorySource::Plan as u8
            && a.events & FAULT_BITS & !not_holding(row.kind) == 0
        {
            // Beats sent during this tick (a promotion's first `Running`) count.
            self.job.poll_beats();
            let Some(o) = self.open.as_mut() else { return };
            let worker_back = match row.target {
                None => true,
                Some(_) if row.kind == FaultType::KillStandby => standby_back,
                Some(w) => self.job.beats[w as usize].is_some_and(|(pid, state, t)| {
                    let new_pid = Some(pid) != o.pid;
                    state == WorkerState::Running as u8
                        && if replaced {
                            new_pid && t >= o.at_ns
                        } else {
                            t >= o.ends_ns
                                && (!matches!(row.kind, FaultType::Kill | FaultType::KillBoth)
                                    || new_pid)
                        }
                }),
            };
            if worker_back {
                o.outcome.recovered = true;
                o.outcome.recover_ticks = Some(ticks);
                o.outcome.recover_ms = Some(ms);
            }
        }
    }

    /// Receive and judge everything published until `until` (none of it answers a tick).
    fn listen(&mut self, until: Instant, ego: Vec2) -> Result<()> {
        loop {
            self.job.poll_beats();
            let stack = self.job.stack()?;
            let next = until.min(Instant::now() + Duration::from_millis(20));
            let got = stack
                .client
                .receive_active_until(next)?
                .map(|s| (*s.user_header(), *s.payload()));
            match got {
                Some((h, a)) => {
                    self.observe(&h, &a, false, ego);
                    // The vehicle takes the newest trajectory it is sent.
                    self.job.last_traj = Some(a.trajectory);
                }
                None if Instant::now() >= until => return Ok(()),
                None => {}
            }
        }
    }

    /// Publish `(h, s)` and wait for the answer of tick `h.seq`, judging everything received.
    /// `None`: no answer within [`TICK_TIMEOUT`] (a supervisor that died is restarted and the
    /// tick published again, once).
    fn step(&mut self, h: &Header, s: &SceneInput, ego: Vec2) -> Result<Option<ActiveTrajectory>> {
        for attempt in 0..2 {
            self.job.stats.ticks += 1;
            self.job.stack()?.client.publish(h, s)?;
            // While the supervisor is stopped on purpose (`stall_supervisor`), its answer is not
            // waited for beyond a tick: the vehicle is on its guard, and the scene may never be
            // answered (one that waits out its tick in the queue is dropped).
            let stalled = self.open.as_ref().is_some_and(|o| {
                o.outcome.fault.row.kind == FaultType::StallSupervisor && Instant::now() < o.ends_at
            });
            let until = Instant::now() + if stalled { self.t_safe } else { TICK_TIMEOUT };
            loop {
                let expected = self.job.expect_death;
                let stack = self.job.stack()?;
                let got = stack
                    .client
                    .receive_active_until(until.min(Instant::now() + Duration::from_millis(200)))?
                    .map(|x| (*x.user_header(), *x.payload()));
                match got {
                    Some((hh, a)) => {
                        let current = a.tick == h.seq;
                        self.observe(&hh, &a, current, ego);
                        if current {
                            return Ok(Some(a));
                        }
                        // The vehicle takes the newest trajectory it is sent.
                        self.job.last_traj = Some(a.trajectory);
                    }
                    None => {
                        if !stack.alive() {
                            if expected {
                                // Killed on purpose: a new stack takes over while the world
                                // goes on; this tick is not answered.
                                self.job.end_stack();
                                self.job.take_over()?;
                                return Ok(None);
                            }
                            tracing::error!(
                                prefix = stack.process.prefix(),
                                "the supervisor died; starting a new stack"
                            );
                            self.job.end_stack();
                            break;
                        }
                        if Instant::now() >= until && stalled {
                            return Ok(None);
                        }
                        if Instant::now() >= until {
                            self.job.stats.unanswered += 1;
                            self.job.poll_beats();
                            if !self
                                .job
                                .heard_within(WorkerKind::Supervisor, Duration::from_secs(1))
                            {
                                // Alive, silent and answering nothing: hung. Replaced like a
                                // crashed one (and counted as one: it does not stop on SIGINT).
                                tracing::error!(
                                    tick = h.seq,
                                    "no answer within {TICK_TIMEOUT:?} and no heartbeat from the supervisor: hung; starting a new stack"
                                );
                                self.job.end_stack();
                            } else {
                                tracing::error!(tick = h.seq, "no answer within {TICK_TIMEOUT:?}");
                            }
                            return Ok(None);
                        }
                    }
                }
            }
            if attempt == 1 {
                self.job.stats.unanswered += 1;
            }
        }
        Ok(None)
    }

    fn close(&mut self) {
        let Some(o) = self.open.take() else { return };
        let mut out = o.outcome;
        out.unsafe_trajectories = self.job.stats.unsafe_trajectories - o.unsafe_at_start;
        if let (Some(w), FaultType::Delay | FaultType::Drop | FaultType::Corrupt | FaultType::Lie) =
            (out.fault.row.target, out.fault.row.kind)
        {
            // Whatever of the command is left must not leak into the next scenario.
            if let Some(s) = self.job.stack.as_mut() {
                let _ = s.inj.command(w, FaultKind::Clear, 0, 0, 0);
            }
        }
        self.silent = false;
        self.silent_left = 0;
        self.forge_left = 0;
        self.drop_left = 0;
        self.outcomes.push(out);
    }

    /// Inject `f` (process faults now; input faults are applied by the caller). Returns false
    /// when it cannot be injected yet (its worker is not up).
    fn inject(&mut self, f: &Fault) -> Result<bool> {
        self.close();
        let mut pid = None;
        let now = Instant::now();
        let mut ends_at = now;
        if let Some(w) = f.row.target {
            self.job.poll_beats();
            let Some(p) = self.job.live_pid(w) else {
                return Ok(false);
            };
            let spare = self.job.live_standby(w);
            if matches!(f.row.kind, FaultType::KillStandby | FaultType::KillBoth) && spare.is_none()
            {
                // Its standby is not up yet (after a promotion, a new one loads its model).
                return Ok(false);
            }
            pid = Some(p);
            let stack = self.job.stack()?;
            match f.row.kind {
                FaultType::Kill => signal(p, libc::SIGKILL)?,
                FaultType::KillStandby => {
                    pid = spare;
                    signal(spare.expect("checked above"), libc::SIGKILL)?
                }
                FaultType::KillBoth => {
                    // The standby first: the worker's death must find nothing to promote.
                    signal(spare.expect("checked above"), libc::SIGKILL)?;
                    signal(p, libc::SIGKILL)?
                }
                FaultType::Stall => ends_at = stop_for(p, f.ms, now)?,
                FaultType::Delay => stack.inj.command(w, FaultKind::Delay, f.ms, f.count, 0)?,
                FaultType::Drop => stack.inj.command(w, FaultKind::Drop, 0, f.count, 0)?,
                FaultType::Corrupt => stack.inj.command(w, FaultKind::Corrupt, 0, f.count, 0)?,
                FaultType::Lie => stack.inj.command(w, FaultKind::Lie, 0, f.count, 0)?,
                _ => unreachable!("process kinds only"),
            }
        } else if matches!(f.row.kind, FaultType::SourceStop | FaultType::SceneFlood) {
            ends_at = now + Duration::from_millis(f.ms as u64);
        } else if f.row.kind == FaultType::KillSupervisor {
            let stack = self.job.stack()?;
            let Some(p) = stack.process.pid() else {
                return Ok(false);
            };
            signal(p, libc::SIGKILL)?;
            pid = Some(p);
            self.job.expect_death = true;
        } else if f.row.kind == FaultType::StallSupervisor {
            let stack = self.job.stack()?;
            let Some(p) = stack.process.pid() else {
                return Ok(false);
            };
            ends_at = stop_for(p, f.ms, now)?;
            pid = Some(p);
        }
        self.injected.fetch_add(1, Ordering::Relaxed);
        let ends_ns = now_ns() + ends_at.duration_since(now).as_nanos() as u64;
        self.open = Some(Open {
            outcome: Outcome::new(f, &self.scenario, true, None),
            at: now,
            at_ns: now_ns() - now.elapsed().as_nanos() as u64,
            pid,
            ends_at,
            ends_ns,
            unsafe_at_start: self.job.stats.unsafe_trajectories,
        });
        Ok(true)
    }

    /// Publish copies of the last real scene (distinct seqs, its time) at 1 kHz for `ms`.
    fn flood(&mut self, ms: u32, ego: Vec2) -> Result<()> {
        let Some((h, s)) = self.prev.as_ref().map(|(h, s)| (*h, s.clone())) else {
            return Ok(());
        };
        let start = Instant::now();
        for j in 0..ms as u64 {
            let mut hh = h;
            hh.seq = h.seq + 1_000_000 + j;
            self.job.stack()?.inj.publish_scene(&hh, &s)?;
            // Judge the answers as they come (the subscriber holds only a few).
            self.listen(start + Duration::from_millis(j + 1), ego)?;
        }
        // Let the stack work off what it buffered before the real tick goes out: the campaign's
        // subscriber holds 4 answers, and the answer to the real tick must not be overwritten
        // by answers to flood scenes the supervisor still had queued (it takes scenes from the
        // campaign's two publishers in no fixed order). Its queue is empty once it answered the
        // last flood scene (the newest is never dropped) or published a stop on its own (no
        // scene for 3 ticks).
        let last = h.seq + 1_000_000 + ms.saturating_sub(1) as u64;
        let until = Instant::now() + Duration::from_secs(3);
        loop {
            let stack = self.job.stack()?;
            match stack
                .client
                .receive_active_until(until)?
                .map(|s| (*s.user_header(), *s.payload()))
            {
                Some((hh, a)) => {
                    self.observe(&hh, &a, false, ego);
                    self.job.last_traj = Some(a.trajectory);
                    if a.tick == last || hh.at(Stage::Source).is_none() {
                        break;
                    }
                }
                None => break,
            }
        }
        Ok(())
    }

    fn finish(mut self) -> Vec<Outcome> {
        self.close();
        for f in &self.faults[self.next..] {
            let note = if f.row.kind == FaultType::AgentDrop {
                "not injected: no agent near the ego until the scenario ended"
            } else {
                "not injected: its worker was not up until the scenario ended"
            };
            self.outcomes
                .push(Outcome::new(f, &self.scenario, false, Some(note.into())));
        }
        self.outcomes
    }
}

impl Planner for FaultPlanner<'_, '_, '_> {
    fn name(&self) -> &str {
        "vigil"
    }

    fn reset(&mut self, _: &vigil_sim::scenario::Scenario, _: &vigil_sim::log::Log) -> Result<()> {
        // A new episode: its first trajectory need not continue the last scenario's.
        self.job.checker.reset();
        if std::mem::take(&mut self.job.degraded) {
            self.job.end_stack();
        }
        Ok(())
    }

    fn plan(
        &mut self,
        header: &Header,
        scene: &SceneInput,
        world: &WorldView<'_>,
    ) -> Result<PlanOutput> {
        self.tick = world.tick;
        self.true_time = header.scene_time_ns;
        let e = scene.ego_now();
        let ego = Vec2::new(e.x, e.y);
        self.job.poll_beats();
        if self.pacing()
            && let Some(t) = self.last_release
        {
            // Judge what arrives meanwhile (stops while silent, late answers).
            self.listen(t + self.t_safe, ego)?;
        }
        self.last_release = Some(Instant::now());
        if !self.job.ready()? {
            // The stack taking over from a killed supervisor still starts: nothing hears this
            // tick, the vehicle is on its guard.
            return self.hold();
        }

        // A stack that gave a worker up only stops, as designed: that was an earlier fault's
        // outcome. The next fault of this scenario goes into a fresh stack (a new supervisor
        // taking over the drive), or it would have nothing to break.
        if self.job.degraded
            && self
                .faults
                .get(self.next)
                .is_some_and(|f| f.tick <= self.tick)
        {
            self.close();
            self.job.end_stack();
            self.job.degraded = false;
        }
        // The fault of this tick (a process fault whose worker is not up waits for it, an
        // agent drop for an agent near the ego).
        let target = drop_target(scene);
        let mut input = None;
        if let Some(f) = self
            .faults
            .get(self.next)
            .filter(|f| f.tick <= self.tick)
            .cloned()
            && (f.row.kind != FaultType::AgentDrop || target.is_some())
            && self.inject(&f)?
        {
            self.next += 1;
            if !f.row.is_process() {
                input = Some(f);
            }
        }
        if let Some(f) = input
            .as_ref()
            .filter(|f| f.row.kind == FaultType::SourceStop)
        {
            self.silent = true;
            self.silent_left = (f.ms as usize).div_ceil(self.t_safe.as_millis() as usize);
        }
        if self.silent_left > 0 {
            // The source says nothing this tick; the vehicle follows what it was sent last.
            self.silent_left -= 1;
            if self.silent_left == 0 {
                // Listen until the next release, then resume.
                let until = self.last_release.unwrap_or_else(Instant::now) + self.t_safe;
                self.listen(until, ego)?;
                self.silent = false;
            }
            return self.hold();
        }
        if let Some(f) = input
            .as_ref()
            .filter(|f| f.row.kind == FaultType::SceneFlood)
        {
            self.flood(f.ms, ego)?;
        }
        if let Some(f) = input
            .as_ref()
            .filter(|f| f.row.kind == FaultType::ForgedVerdict)
        {
            self.forge_left = f.count.max(1) as usize;
        }
        if let Some(f) = input
            .as_ref()
            .filter(|f| f.row.kind == FaultType::AgentDrop)
        {
            self.drop_left = f.count.max(1) as usize;
            self.drop_id = target.expect("checked before injecting");
        }
        if self.forge_left > 0 {
            self.forge_left -= 1;
            let plan_id = self.plan_id;
            self.job.stack()?.inj.forge_verdict(header.seq, plan_id)?;
        }
        let answer = match input.as_ref().map(|f| f.row.kind) {
            Some(
                kind @ (FaultType::SceneNan
                | FaultType::SceneBackwards
                | FaultType::SceneRepeat
                | FaultType::SceneOverCapacity
                | FaultType::SceneTeleport),
            ) => {
                let mut h = *header;
                let mut s: Box<SceneInput> = Box::new(*scene);
                let prev_t = self
                    .prev
                    .as_ref()
                    .map_or(header.scene_time_ns - DT_NS, |p| p.0.scene_time_ns);
                corrupt_scene(kind, &mut h, &mut s, prev_t);
                self.step(&h, &s, ego)?
            }
            _ if self.drop_left > 0 => {
                self.drop_left -= 1;
                let mut s: Box<SceneInput> = Box::new(*scene);
                drop_agent(&mut s, self.drop_id);
                self.step(header, &s, ego)?
            }
            _ => self.step(header, scene, ego)?,
        };
        match &mut self.prev {
            Some((h, s)) => {
                *h = *header;
                **s = *scene;
            }
            None => self.prev = Some((*header, Box::new(*scene))),
        }
        match answer {
            Some(a) => {
                self.job.last_traj = Some(a.trajectory);
                self.plan_id = a.plan_id;
                let mut out = PlanOutput::new(a.trajectory);
                out.events = a.events;
                Ok(out)
            }
            None => self.hold(),
        }
    }
}

impl FaultPlanner<'_, '_, '_> {
    /// What the vehicle tracks on a tick with no answer: the newest trajectory, or its guard's
    /// stop once the stack has been silent for a tick and a half (which detects a killed supervisor).
    fn hold(&mut self) -> Result<PlanOutput> {
        let Some(t) = self.guard.track(self.true_time).copied() else {
            bail!("the stack has not published any trajectory yet");
        };
        // What the vehicle follows now: a late answer is judged from where that has it (on its
        // guard's stop, the vehicle is behind where the last answer would have it).
        self.job.last_traj = Some(t);
        if self.guard.engaged()
            && let Some(o) = self.open.as_mut()
            && !o.outcome.recovered
        {
            o.outcome.fallback_ticks += 1;
            if matches!(
                o.outcome.fault.row.kind,
                FaultType::KillSupervisor | FaultType::StallSupervisor
            ) && !o.outcome.detected
            {
                o.outcome.detected = true;
                o.outcome.detect_ticks = Some(self.tick - o.outcome.fault.tick);
                o.outcome.detect_ms = Some(o.at.elapsed().as_secs_f64() * 1e3);
            }
        }
        Ok(PlanOutput::new(t))
    }
}

/// SIGSTOP `pid` now and SIGCONT it `ms` later (in the background); when that is, from `now`.
/// A process gone meanwhile (a stalled worker the supervisor killed as hung) is not continued.
fn stop_for(pid: u32, ms: u32, now: Instant) -> Result<Instant> {
    signal(pid, libc::SIGSTOP)?;
    let d = Duration::from_millis(ms as u64);
    std::thread::spawn(move || {
        std::thread::sleep(d);
        let _ = signal(pid, libc::SIGCONT);
    });
    Ok(now + d)
}

/// One scenario's results.
struct ScenarioResult {
    report: ScenarioReport,
    outcomes: Vec<Outcome>,
}

/// A whole run (with or without faults).
struct RunResult {
    report: Report,
    outcomes: Vec<Outcome>,
    stats: RunStats,
    seconds: f64,
}

#[allow(clippy::too_many_arguments)]
fn run_all(
    run: &'static str,
    spec: &Spec,
    suite: &Suite,
    selected: &[usize],
    passes: usize,
    faults: &[Fault],
    mode: AgentMode,
    jobs: usize,
    pb: &ProgressBar,
    injected: &AtomicUsize,
) -> Result<RunResult> {
    let t0 = Instant::now();
    let job_ids = AtomicUsize::new(0);
    let t_safe = Duration::from_secs_f64(spec.cfg.scheduling.t_safe);
    // `VIGIL_CAMPAIGN_ONLY=<part of a scenario name>` runs only the matching scenario runs, with
    // the faults the whole campaign's schedule gives them (to reproduce one outcome).
    let only = std::env::var("VIGIL_CAMPAIGN_ONLY").unwrap_or_default();
    let runs: Vec<usize> = (0..selected.len() * passes)
        .filter(|&k| {
            let e = &suite.entries[selected[k % selected.len()]];
            only.is_empty() || format!("{}/{:03}", e.kind.name(), e.index).contains(&only)
        })
        .collect();
    let (results, stats) = vigil_sim::par::map_fold(
        runs.len(),
        jobs,
        || Job::new(spec, run, job_ids.fetch_add(1, Ordering::Relaxed)),
        |job, i| -> Result<ScenarioResult> {
            let k = runs[i];
            let idx = selected[k % selected.len()];
            let mut scn = suite.scenario(idx)?;
            // A later pass is a new episode, with sequence numbers after every earlier pass's.
            let episode = idx + (k / selected.len()) * suite.entries.len();
            scn.index = episode as u32;
            let log = vigil_sim::log::generate(&scn);
            let mut seq = (episode * suite.ticks) as u64;
            let first_seq = seq;
            let mut mine: Vec<Fault> = faults.iter().filter(|f| f.scenario == k).cloned().collect();
            mine.sort_by_key(|f| f.tick);
            let obstacles: Vec<vigil_metric::geom::Obb> =
                scn.obstacles.iter().map(|o| o.bbox).collect();
            let mut p = FaultPlanner {
                job,
                truth: Truth {
                    road: &scn.net,
                    shape: scn.ego_shape(),
                    obstacles: &obstacles,
                    // Replayed agents follow the log whatever the ego does; reactive ones do not.
                    frames: (mode == AgentMode::NonReactive).then_some(log.frames.as_slice()),
                },
                scenario: scn.name.clone(),
                faults: mine,
                next: 0,
                open: None,
                outcomes: vec![],
                prev: None,
                silent_left: 0,
                forge_left: 0,
                drop_left: 0,
                drop_id: 0,
                guard: Guard::new(&spec.cfg),
                plan_id: 0,
                silent: false,
                last_release: None,
                tick: 0,
                t_safe,
                injected,
                trace: std::env::var("VIGIL_CAMPAIGN_TRACE")
                    .is_ok_and(|t| !t.is_empty() && scn.name.contains(&t)),
                true_time: 0,
                first_seq,
            };
            let rec = vigil_sim::world::run(
                &scn,
                &log,
                &mut p,
                RunOptions {
                    mode,
                    validate: false,
                },
                &mut seq,
            );
            let outcomes = p.finish();
            let rec = rec?;
            let m = vigil_sim::world::evaluate_run(&scn, &log, &rec);
            pb.inc(1);
            pb.set_message(format!(
                "{run}: faults {}/{}",
                injected.load(Ordering::Relaxed),
                faults.len()
            ));
            Ok(ScenarioResult {
                report: ScenarioReport {
                    name: scn.name.clone(),
                    scenario_type: scn.kind,
                    seed: scn.seed,
                    index: scn.index,
                    metrics: m,
                    monitor_ade_m: None,
                    monitor_fde_m: None,
                    timeline: None,
                },
                outcomes,
            })
        },
        |mut job| {
            job.end_stack();
            job.stats
        },
    );
    let mut reports = vec![];
    let mut outcomes = vec![];
    for r in results {
        let r = r?;
        reports.push(r.report);
        outcomes.extend(r.outcomes);
    }
    let mut all = RunStats::default();
    for s in stats {
        all.merge(s);
    }
    outcomes.sort_by_key(|o| o.fault.id);
    Ok(RunResult {
        report: Report::new(&suite.name, "vigil", mode.tag(), reports),
        outcomes,
        stats: all,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// Ticks after its scheduled tick an `agent_drop` may wait for an agent near the ego.
const DROP_WAIT: usize = 20;

/// An `agent_drop` needs an agent near the ego: each one whose slot is not the first of its
/// scenario pass or has none in the scenario's log (within 0.8 × [`DROP_RANGE`] of the logged
/// ego, from its tick for [`DROP_WAIT`] ticks) swaps scenario and tick with the first fault of
/// another kind whose slot is. The first fault of a pass finds the vehicle where its own
/// driving took it, near the log; after an earlier fault it may have stopped far behind the
/// agents (a worker given up). Roads without other agents keep their other faults; a drop
/// that finds no such slot keeps the best it has; the schedule stays seeded.
fn place_agent_drops(faults: &mut [Fault], suite: &Suite, selected: &[usize]) -> Result<()> {
    let w0 = vigil_sim::scenario::WARMUP_TICKS;
    let mut near: Vec<Option<Vec<bool>>> = vec![None; selected.len()];
    let mut has_agent = |k: usize, tick: usize| -> Result<bool> {
        let i = k % selected.len();
        if near[i].is_none() {
            let log = vigil_sim::log::generate(&suite.scenario(selected[i])?);
            let r = 0.8 * DROP_RANGE as f64;
            near[i] = Some(
                log.frames
                    .iter()
                    .zip(&log.ego)
                    .map(|(f, e)| f.iter().any(|a| (a.x - e.x).hypot(a.y - e.y) <= r))
                    .collect(),
            );
        }
        let n = near[i].as_ref().expect("filled above");
        Ok((tick..tick + DROP_WAIT).any(|t| n.get(w0 + t).copied().unwrap_or(false)))
    };
    // The earliest tick of each scenario pass (slots move between faults, this does not).
    let mut first = std::collections::HashMap::new();
    for f in faults.iter() {
        let t = first.entry(f.scenario).or_insert(f.tick);
        *t = (*t).min(f.tick);
    }
    let is_first = |f: &Fault| first.get(&f.scenario) == Some(&f.tick);
    for want_first in [true, false] {
        for i in 0..faults.len() {
            if faults[i].row.kind != FaultType::AgentDrop
                || (is_first(&faults[i]) || !want_first)
                    && has_agent(faults[i].scenario, faults[i].tick)?
            {
                continue;
            }
            let mut with = None;
            for (j, f) in faults.iter().enumerate() {
                if f.row.kind != FaultType::AgentDrop
                    && (is_first(f) || !want_first)
                    && has_agent(f.scenario, f.tick)?
                {
                    with = Some(j);
                    break;
                }
            }
            if let Some(j) = with {
                let (s, t) = (faults[i].scenario, faults[i].tick);
                faults[i].scenario = faults[j].scenario;
                faults[i].tick = faults[j].tick;
                faults[j].scenario = s;
                faults[j].tick = t;
            }
        }
    }
    Ok(())
}

/// The JSON report.
#[derive(Debug, Serialize)]
struct CampaignReport<'a> {
    suite: &'a str,
    mode: &'a str,
    seed: u64,
    scenarios: usize,
    /// Passes over the scenarios with faults (the run without faults makes one).
    passes: usize,
    jobs: usize,
    overrides: Vec<String>,
    faults: usize,
    injected: usize,
    detected: usize,
    recovered: usize,
    /// Recovery p99 over the workers' kills and stalls, ms ([`crate::stats::recovery_p99_ms`]).
    recovery_p99_ms: Option<f64>,
    unsafe_trajectories: u64,
    supervisor_crashes: u64,
    restarts: u64,
    collisions_with_faults: usize,
    collisions_without_faults: Option<usize>,
    collisions_only_with_faults: Vec<String>,
    composite_with_faults: f64,
    composite_without_faults: Option<f64>,
    seconds: f64,
    rows: Vec<RowStats>,
    outcomes: &'a [Outcome],
    with_faults: &'a RunStats,
    without_faults: Option<&'a RunStats>,
    report_with_faults: &'a Report,
    report_without_faults: Option<&'a Report>,
}

/// Run a campaign.
pub fn run(cfg: &Config, src: &ConfigSource, args: &crate::cli::CampaignArgs) -> Result<()> {
    let t0 = Instant::now();
    if args.jobs == 0 {
        bail!("--jobs 0: need at least one stack");
    }
    let suite = Suite::load(&args.suite, &src.suites_dir())?;
    let selected = suite.select(&args.types, args.limit)?;
    // More faults than one pass of the scenarios has slots for: the faulted run goes over them
    // again (each pass a new episode of every scenario, its own share of the schedule).
    let passes = args
        .faults
        .div_ceil((selected.len() * slots_per_scenario(suite.ticks)).max(1))
        .max(1);
    let mut faults = schedule(args.faults, selected.len() * passes, suite.ticks, args.seed)?;
    place_agent_drops(&mut faults, &suite, &selected)?;
    // The campaign's own first, the command line's `--set`s after them (they win).
    let mut overrides: Vec<String> = CAMPAIGN_OVERRIDES.iter().map(|s| s.to_string()).collect();
    overrides.extend(src.overrides.iter().cloned());
    let effective =
        Config::load(&src.path, &overrides).context("the campaign's stack configuration")?;
    let (logs, keep_logs) = match &args.logs {
        Some(d) => (d.clone(), true),
        None => (
            std::env::temp_dir().join(format!("vigil-campaign-{}", std::process::id())),
            false,
        ),
    };
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let spec = Spec {
        exe: vigil_client::vigil_exe(),
        config: src.path.clone(),
        overrides: overrides.clone(),
        prefix: format!("{}_fc{}", cfg.ipc.prefix, std::process::id() % 100_000),
        logs: logs.clone(),
        cfg: effective,
    };
    let mode = if args.reactive {
        AgentMode::Reactive
    } else {
        AgentMode::NonReactive
    };
    let runs = if args.no_baseline { 1 } else { 2 };
    let pb = ProgressBar::new(((runs - 1 + passes) * selected.len()) as u64);
    pb.set_style(
        ProgressStyle::with_template(
            "{spinner} {msg} [{bar:40}] {pos}/{len} scenarios {elapsed_precise} eta {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    let injected = AtomicUsize::new(0);
    let baseline = if args.no_baseline {
        None
    } else {
        pb.set_message("without faults");
        Some(run_all(
            "baseline",
            &spec,
            &suite,
            &selected,
            1,
            &[],
            mode,
            args.jobs,
            &pb,
            &injected,
        )?)
    };
    pb.set_message(format!("faults 0/{}", faults.len()));
    let faulted = run_all(
        "faults", &spec, &suite, &selected, passes, &faults, mode, args.jobs, &pb, &injected,
    )?;
    pb.finish_and_clear();

    let rows = row_stats(&faulted.outcomes);
    let n_injected = faulted.outcomes.iter().filter(|o| o.injected).count();
    let detected = faulted.outcomes.iter().filter(|o| o.detected).count();
    let recovered = faulted.outcomes.iter().filter(|o| o.recovered).count();
    let recovery_p99 = crate::stats::recovery_p99_ms(&faulted.outcomes);
    let unsafe_total = faulted.stats.unsafe_trajectories
        + baseline.as_ref().map_or(0, |b| b.stats.unsafe_trajectories);
    let crashes = faulted.stats.supervisor_crashes
        + baseline.as_ref().map_or(0, |b| b.stats.supervisor_crashes);
    let restarts: u64 = faulted.stats.new_pids.values().sum();
    let collided = |r: &Report| -> Vec<String> {
        r.scenarios
            .iter()
            .filter(|s| s.metrics.at_fault_collision)
            .map(|s| s.name.clone())
            .collect()
    };
    let with = collided(&faulted.report);
    let without = baseline.as_ref().map(|b| collided(&b.report));
    let only_with: Vec<String> = with
        .iter()
        .filter(|n| without.as_ref().is_none_or(|w| !w.contains(n)))
        .cloned()
        .collect();

    println!(
        "fault campaign: suite {} ({} scenarios{}, {}), {} faults, seed {}, {} jobs",
        suite.name,
        selected.len(),
        if passes > 1 {
            format!(" × {passes} passes with faults")
        } else {
            String::new()
        },
        if args.reactive {
            "reactive (R)"
        } else {
            "non-reactive (NR)"
        },
        faults.len(),
        args.seed,
        args.jobs
    );
    print!("{}", table(&rows));
    let fs = &faulted.stats;
    println!(
        "with faults:    composite {:.2}  collisions {}  fallbacks {} ({} ticks)  deadline_misses {}  scenes_rejected {}  agent_lost_ticks {}  ticks {} answered {} unanswered {}  other answers {}  checked {}  unsafe {}  stacks {}",
        faulted.report.overall.score,
        with.len(),
        fs.stack.fallbacks,
        fs.stack.fallback_ticks,
        fs.stack.deadline_misses(),
        fs.stack.scenes_rejected,
        fs.stack.agent_lost_ticks,
        fs.ticks,
        fs.answered,
        fs.unanswered,
        fs.other_answers,
        fs.checked,
        fs.unsafe_trajectories,
        fs.stacks_started
    );
    if let Some(b) = &baseline {
        let bs = &b.stats;
        println!(
            "without faults: composite {:.2}  collisions {}  fallbacks {} ({} ticks)  deadline_misses {}  scenes_rejected {}  agent_lost_ticks {}  ticks {} answered {} unanswered {}  other answers {}  checked {}  unsafe {}  restarts {}",
            b.report.overall.score,
            without.as_ref().map_or(0, |w| w.len()),
            bs.stack.fallbacks,
            bs.stack.fallback_ticks,
            bs.stack.deadline_misses(),
            bs.stack.scenes_rejected,
            bs.stack.agent_lost_ticks,
            bs.ticks,
            bs.answered,
            bs.unanswered,
            bs.other_answers,
            bs.checked,
            bs.unsafe_trajectories,
            bs.restarts.values().sum::<u64>()
        );
    }
    if !only_with.is_empty() {
        println!("collisions only with faults: {}", only_with.join(", "));
        for n in &only_with {
            let fs: Vec<String> = faulted
                .outcomes
                .iter()
                .filter(|o| &o.scenario_name == n)
                .map(|o| format!("{}@{}", o.fault.row.name(), o.fault.tick))
                .collect();
            println!("  {n}: {}", fs.join(", "));
        }
    }
    let restarts_by: Vec<String> = faulted
        .stats
        .new_pids
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    println!(
        "restarts: {} ({}; the supervisors' reports: {})  WORKER_RESTARTED bits seen: {}  workers given up: {}",
        restarts,
        restarts_by.join(", "),
        faulted.stats.restarts.values().sum::<u64>(),
        faulted.stats.restart_bits,
        if faulted.stats.workers_given_up.is_empty() {
            "none".to_string()
        } else {
            faulted.stats.workers_given_up.join(", ")
        }
    );
    for o in faulted
        .outcomes
        .iter()
        .filter(|o| !o.injected || !o.detected || !o.recovered)
    {
        println!(
            "  fault {} {} at {} tick {} (ms {}, count {}): {}{}",
            o.fault.id,
            o.fault.row.name(),
            o.scenario_name,
            o.fault.tick,
            o.fault.ms,
            o.fault.count,
            if !o.injected {
                "not injected"
            } else if !o.detected {
                "not detected"
            } else {
                "not recovered within the scenario"
            },
            o.note.as_ref().map_or(String::new(), |n| format!(" ({n})"))
        );
    }
    for f in faulted
        .stats
        .findings
        .iter()
        .chain(baseline.iter().flat_map(|b| b.stats.findings.iter()))
    {
        println!(
            "  unsafe [{}] {} tick {} (answer {}) during {:?}: {:?}",
            f.run, f.scenario, f.tick, f.answer_tick, f.open_fault, f.problem
        );
    }
    let seconds = t0.elapsed().as_secs_f64();
    println!(
        "wall time: {:.0} s (without faults {:.0} s, with faults {:.0} s); stack logs: {}",
        seconds,
        baseline.as_ref().map_or(0.0, |b| b.seconds),
        faulted.seconds,
        if keep_logs {
            logs.display().to_string()
        } else {
            "removed".into()
        }
    );
    if let Some(path) = &args.json {
        let r = CampaignReport {
            suite: &suite.name,
            mode: mode.tag(),
            seed: args.seed,
            scenarios: selected.len(),
            passes,
            jobs: args.jobs,
            overrides: overrides.clone(),
            faults: faults.len(),
            injected: n_injected,
            detected,
            recovered,
            unsafe_trajectories: unsafe_total,
            recovery_p99_ms: recovery_p99.filter(|r| r.is_finite()),
            supervisor_crashes: crashes,
            restarts,
            collisions_with_faults: with.len(),
            collisions_without_faults: without.as_ref().map(|w| w.len()),
            collisions_only_with_faults: only_with.clone(),
            composite_with_faults: faulted.report.overall.score,
            composite_without_faults: baseline.as_ref().map(|b| b.report.overall.score),
            seconds,
            rows: rows.clone(),
            outcomes: &faulted.outcomes,
            with_faults: &faulted.stats,
            without_faults: baseline.as_ref().map(|b| &b.stats),
            report_with_faults: &faulted.report,
            report_without_faults: baseline.as_ref().map(|b| &b.report),
        };
        std::fs::write(path, serde_json::to_string_pretty(&r)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if !keep_logs {
        let _ = std::fs::remove_dir_all(&logs);
    }
    let recovery = match recovery_p99 {
        Some(r) if r.is_finite() => format!("{r:.0}"),
        Some(_) => "unrecovered".to_string(),
        None => "none".to_string(),
    };
    println!(
        "faults: {}  detected: {}  unsafe_trajectories: {}  supervisor_crashes: {}  restarts: {}  recovery_p99_ms: {}",
        faults.len(),
        detected,
        unsafe_total,
        crashes,
        restarts,
        recovery
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agent_drops_go_first_in_their_pass_where_the_log_has_an_agent_near_the_ego() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/suites");
        let suite = Suite::load("val", &dir).unwrap();
        let selected = suite.select(&[], None).unwrap();
        let passes = 4;
        let mut faults = schedule(1000, selected.len() * passes, suite.ticks, 1).unwrap();
        let before: Vec<(usize, usize)> = faults.iter().map(|f| (f.scenario, f.tick)).collect();
        place_agent_drops(&mut faults, &suite, &selected).unwrap();
        // The same slots, only moved between faults.
        let mut a = before.clone();
        let mut b: Vec<(usize, usize)> = faults.iter().map(|f| (f.scenario, f.tick)).collect();
        a.sort();
        b.sort();
        assert_eq!(a, b);
        let drops: Vec<&Fault> = faults
            .iter()
            .filter(|f| f.row.kind == FaultType::AgentDrop)
            .collect();
        // 1000 faults over the 35 rows: 28 or 29 each.
        assert!(drops.len() >= 28, "{}", drops.len());
        let w0 = vigil_sim::scenario::WARMUP_TICKS;
        for d in drops {
            // First of its pass: no other fault of the scenario comes before it.
            assert!(
                !faults
                    .iter()
                    .any(|f| f.scenario == d.scenario && f.tick < d.tick),
                "{d:?}"
            );
            // Some agent of the log within the drop's range of the logged ego in its window.
            let log = vigil_sim::log::generate(
                &suite
                    .scenario(selected[d.scenario % selected.len()])
                    .unwrap(),
            );
            let near = (d.tick..d.tick + DROP_WAIT).any(|t| {
                log.frames
                    .get(w0 + t)
                    .zip(log.ego.get(w0 + t))
                    .is_some_and(|(f, e)| {
                        f.iter()
                            .any(|a| (a.x - e.x).hypot(a.y - e.y) <= DROP_RANGE as f64)
                    })
            });
            assert!(near, "{d:?}");
        }
    }

    #[test]
    fn schedule_is_balanced_seeded_and_spaced() {
        let a = schedule(200, 140, 150, 1).unwrap();
        assert_eq!(a.len(), 200);
        let b = schedule(200, 140, 150, 1).unwrap();
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
        let c = schedule(200, 140, 150, 2).unwrap();
        assert_ne!(format!("{a:?}"), format!("{c:?}"));
        let rows = Row::all();
        assert_eq!(rows.len(), 35);
        for row in rows {
            let n = a.iter().filter(|f| f.row == row).count();
            // 200 faults over 35 rows: 5 or 6 each.
            assert!((5..=6).contains(&n), "{}: {n}", row.name());
        }
        for f in &a {
            assert!(f.tick >= FIRST_TICK && f.tick + WINDOW <= 150, "{f:?}");
        }
        for w in a.windows(2) {
            if w[0].scenario == w[1].scenario {
                assert!(w[1].tick >= w[0].tick + WINDOW, "{w:?}");
            }
        }
        assert!(schedule(300, 140, 150, 1).is_err());
    }

    #[test]
    fn detection_masks() {
        let r = |kind, target| Row { kind, target };
        assert_eq!(
            r(FaultType::SceneNan, None).detect_mask(),
            events::SCENE_REJECTED
        );
        assert_ne!(
            r(FaultType::Drop, Some(WorkerKind::Planner)).detect_mask()
                & events::PLAN_DEADLINE_MISS,
            0
        );
        assert_eq!(
            r(FaultType::Drop, Some(WorkerKind::Planner)).detect_mask()
                & events::VERDICT_DEADLINE_MISS,
            0
        );
        assert_eq!(
            r(FaultType::ForgedVerdict, None).detect_mask(),
            events::FOREIGN_SAMPLE
        );
        assert_eq!(
            r(FaultType::Lie, Some(WorkerKind::Encoder)).detect_mask(),
            events::STALE_SNAPSHOT
        );
        assert_eq!(
            r(FaultType::AgentDrop, None).detect_mask(),
            events::AGENT_LOST
        );
        assert_eq!(
            r(FaultType::KillStandby, Some(WorkerKind::Monitor)).detect_mask(),
            0,
            "a standby's death is nothing the vehicle is told"
        );
        assert_eq!(Row::all().len(), 35);
    }

    #[test]
    fn a_worker_event_detects_only_a_fault_of_the_worker_it_names() {
        let kill = Row {
            kind: FaultType::Kill,
            target: Some(WorkerKind::Monitor),
        };
        let monitor = 1 << WorkerKind::Monitor as u8;
        let planner = 1 << WorkerKind::Planner as u8;
        assert!(kill.detected_by(events::WORKER_FAILED, monitor));
        assert!(kill.detected_by(events::WORKER_RESTARTED, monitor | planner));
        assert!(!kill.detected_by(events::WORKER_FAILED, planner));
        assert!(!kill.detected_by(events::WORKER_FAILED, 0));
        // A stalled monitor is also detected by its own missed verdict, named by the bit.
        let stall = Row {
            kind: FaultType::Stall,
            target: Some(WorkerKind::Monitor),
        };
        assert!(stall.detected_by(events::VERDICT_DEADLINE_MISS, 0));
        assert!(!stall.detected_by(events::PLAN_DEADLINE_MISS, 0));
    }
}
