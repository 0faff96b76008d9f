//! The supervisor's loop: one iteration per scene tick.
//!
//! ```text
//! SceneInput k ─▶ plan_reason? ─▶ (request) ─▶ snapshot k ─▶ verdict k ─▶ (request) ─▶ plan ─▶ ActiveTrajectory k
//! ```
//! The tick starts when the scene source publishes (`Stage::Source` stamp = the release); every
//! deadline is an absolute wall time after the release, so a late encoder eats into the
//! planner's budget and lateness is measured, not only execution time. A periodic, deviation or
//! startup request goes out as soon as the snapshot exists, in parallel with the monitor; a
//! danger verdict or a missed verdict adds one. At most one request is outstanding.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use iceoryx2::prelude::ipc;
use thiserror::Error;
use vigil_interfaces::config::{Config, SchedulingMode};
use vigil_interfaces::ipc::{
    Ipc, IpcError, Message, Publisher, Subscriber, port_pid, publisher_pid,
};
use vigil_interfaces::time::now_ns;
use vigil_interfaces::*;
use vigil_worker::{Heartbeater, Shutdown};

use crate::children::{ChildEvent, Children, Cleaned, Origin, beat_time};
use crate::lost::Lost;
use crate::notify::Notifier;
use crate::scheduler::{Ego, Scheduler, SchedulerConfig};
use vigil_interfaces::report::RunReport;

/// How the supervisor starts its workers.
#[derive(Debug, Clone)]
pub struct SpawnConfig {
    /// The `vigil` executable.
    pub exe: PathBuf,
    /// Arguments after the subcommand (`--config F --set …`).
    pub args: Vec<String>,
}

/// Errors that stop the supervisor.
#[derive(Debug, Error)]
pub enum SupervisorError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The prefix's `active` or `plan_request` already has its one publisher: a stack is
    /// running on it (or died and was not cleaned up yet).
    #[error(
        "another stack is running on the IPC prefix {prefix:?} (its {topic} service has its one publisher); stop it or choose another ipc.prefix: {source}"
    )]
    PrefixInUse {
        prefix: String,
        topic: &'static str,
        source: IpcError,
    },
    #[error("spawning the {worker} worker: {source}")]
    Spawn {
        worker: &'static str,
        source: std::io::Error,
    },
    #[error("real-time placement: {0}")]
    Realtime(#[from] vigil_worker::realtime::RealtimeError),
    #[error("installing the SIGCHLD handler: {0}")]
    Signal(std::io::Error),
}

fn in_use(cfg: &Config, topic: &'static str, source: IpcError) -> SupervisorError {
    SupervisorError::PrefixInUse {
        prefix: cfg.ipc.prefix.clone(),
        topic,
        source,
    }
}

struct Ports {
    scene: Subscriber<SceneInput>,
    snapshot: Subscriber<SceneSnapshot>,
    verdict: Subscriber<SafetyVerdict>,
    plan: Subscriber<Plan>,
    heartbeat: Subscriber<Heartbeat>,
    request: Publisher<PlanRequest>,
    active: Publisher<ActiveTrajectory>,
}

/// Run a stack until `shutdown`: create the services, spawn the workers, serve ticks.
pub fn run(
    cfg: &Config,
    spawn: &SpawnConfig,
    shutdown: Shutdown,
) -> Result<RunReport, SupervisorError> {
    // Before any child exists: a worker's exit wakes the wait for its output.
    crate::sigchld::install().map_err(SupervisorError::Signal)?;
    let ipc = Ipc::new(&cfg.ipc.prefix)?;
    let node = ipc.node("supervisor")?;
    ipc.create_all(&node)?;
    let ports = Ports {
        scene: ipc.subscriber(&node)?,
        snapshot: ipc.subscriber(&node)?,
        verdict: ipc.subscriber(&node)?,
        plan: ipc.subscriber(&node)?,
        heartbeat: ipc.subscriber(&node)?,
        request: ipc
            .publisher(&node)
            .map_err(|source| in_use(cfg, PlanRequest::TOPIC, source))?,
        active: ipc
            .publisher(&node)
            .map_err(|source| in_use(cfg, ActiveTrajectory::TOPIC, source))?,
    };
    let period = Duration::from_millis(cfg.watchdog.heartbeat_period_ms);
    let mut beat = Heartbeater::new(ipc.publisher(&node)?, WorkerKind::Supervisor, period);
    beat.tick()?;

    let mut env = vec![(
        vigil_interfaces::ipc::PREFIX_ENV.to_string(),
        cfg.ipc.prefix.clone(),
    )];
    if cfg.realtime.enabled {
        // The children inherit this process's affinity once it is pinned: tell them the set
        // the stack was started with.
        let cores = vigil_worker::realtime::stack_cores()?;
        let list: Vec<String> = cores.iter().map(usize::to_string).collect();
        env.push((
            vigil_worker::realtime::CORES_ENV.to_string(),
            list.join(","),
        ));
        vigil_worker::realtime::apply(&cfg.realtime, WorkerKind::Supervisor)?;
    }
    let mut children = Children::new(
        spawn.exe.clone(),
        spawn.args.clone(),
        env,
        cfg.watchdog.clone(),
    );
    let mut workers = vec![WorkerKind::Encoder, WorkerKind::Planner];
    if cfg.scheduling.mode == SchedulingMode::Adaptive && cfg.monitor.enabled {
        workers.push(WorkerKind::Monitor);
    }
    for &w in &workers {
        children.spawn(w).map_err(|source| SupervisorError::Spawn {
            worker: w.name(),
            source,
        })?;
    }

    let mut sup = Supervisor {
        cfg: cfg.clone(),
        sched: Scheduler::new(SchedulerConfig::from(cfg)),
        lost: Lost::new(cfg.fallback.lost_radius, cfg.fallback.lost_keep_ms),
        notify: Notifier::from_env(),
        ports,
        children,
        report: RunReport::default(),
        events: Vec::with_capacity(16),
        next_request: 1,
        episode: None,
        last_ego: None,
        last_tick: None,
        last_out_ns: None,
        degraded: false,
        given_up: 0,
        foreign: Foreign::default(),
        ipc_error: false,
        own_pid: port_pid(std::process::id()),
    };
    let result = sup.serve(&node, &mut beat, &shutdown);
    sup.notify.stopping();
    let _ = beat.set_state(WorkerState::Stopping);
    sup.children.shutdown(Duration::from_secs(2));
    for (k, n) in sup.children.restarts() {
        if n > 0 {
            sup.report.restarts.insert(k.name().into(), n as u64);
        }
    }
    sup.report.workers_given_up = sup
        .children
        .given_up()
        .iter()
        .map(|k| k.name().to_string())
        .collect();
    sup.report.foreign_samples = sup.foreign.total;
    (sup.report.starved_misses, sup.report.starvation_kills) = sup.children.starvation();
    let report = sup.report.clone();
    drop(sup);
    let _ = node.blocking_cleanup_dead_nodes(Duration::from_millis(200));
    result.map(|()| report)
}

struct Supervisor {
    cfg: Config,
    sched: Scheduler,
    /// Agents the scene lost, held for the supervisor's own checks.
    lost: Lost,
    /// systemd's readiness and watchdog notifications (no-op outside a `Type=notify` unit).
    notify: Notifier,
    ports: Ports,
    children: Children,
    report: RunReport,
    events: Vec<ChildEvent>,
    next_request: u64,
    episode: Option<u32>,
    last_ego: Option<Ego>,
    last_tick: Option<(u64, i64, Instant)>,
    /// Start time of the last trajectory published (scene time): the output never goes back
    /// before it.
    last_out_ns: Option<i64>,
    /// A worker was given up: the stack only publishes fallbacks from now on.
    degraded: bool,
    /// Workers given up (bit `1 << WorkerKind`), named in every degraded tick.
    given_up: u8,
    /// Samples from processes the supervisor did not spawn, ignored.
    foreign: Foreign,
    /// An IPC error happened since the last answer: the next one says so.
    ipc_error: bool,
    /// This process's own port pid (its own heartbeats come back on the heartbeat topic).
    own_pid: u32,
}

/// Samples on the workers' topics that no worker of this stack published: ignored, counted,
/// named once per topic in the log, flagged in the next published tick.
#[derive(Debug, Default)]
struct Foreign {
    total: u64,
    warned: [&'static str; 8],
    n_warned: usize,
    pending: bool,
}

impl Foreign {
    fn count(&mut self, topic: &'static str, publisher: u32) {
        self.total += 1;
        self.pending = true;
        if self.n_warned < self.warned.len() && !self.warned[..self.n_warned].contains(&topic) {
            self.warned[self.n_warned] = topic;
            self.n_warned += 1;
            tracing::warn!(
                topic,
                publisher,
                "a sample from a process this supervisor did not spawn: ignored (further ones on this topic are counted, not logged)"
            );
        }
    }
}

/// What [`Supervisor::serve`] keeps from one step to the next.
struct ServeState {
    /// The stack has reported `Running` once.
    running: bool,
    last_forgive: Instant,
}

/// IPC errors with no tick served between them after which the supervisor gives up (exit code
/// 4): 5 s of ticks at 10 Hz that all fail, 50 ms when every step fails at once (1 ms apart).
const IPC_ERRORS_IN_A_ROW: u32 = 50;

impl Supervisor {
    fn serve(
        &mut self,
        node: &iceoryx2::node::Node<ipc::Service>,
        beat: &mut Heartbeater,
        shutdown: &Shutdown,
    ) -> Result<(), SupervisorError> {
        let mut state = ServeState {
            running: false,
            last_forgive: Instant::now(),
        };
        // Transient IPC errors (a send or receive that failed) cost the step they happen in, not
        // the stack: the next answer says so (`events::IPC_ERROR`). `IPC_ERRORS_IN_A_ROW` errors
        // with no tick served between them end the loop (exit code 4), for the unit to restart
        // it; steps that only waited (no scene) neither count nor forgive.
        let mut failing = 0u32;
        while !shutdown.requested() {
            match self.serve_step(node, beat, &mut state) {
                Ok(true) => failing = 0,
                Ok(false) => {}
                Err(SupervisorError::Ipc(
                    e @ (IpcError::Send { .. } | IpcError::Receive { .. }),
                )) => {
                    failing += 1;
                    self.ipc_error = true;
                    self.report.ipc_errors += 1;
                    if failing == 1 || failing.is_power_of_two() {
                        tracing::error!(in_a_row = failing, "IPC error; going on: {e}");
                    }
                    if failing >= IPC_ERRORS_IN_A_ROW {
                        tracing::error!(in_a_row = failing, "IPC failing in every step; stopping");
                        return Err(e.into());
                    }
                    // A port that fails at once every time must not spin the loop.
                    std::thread::sleep(Duration::from_millis(1));
                }
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }

    /// One step of [`Self::serve`]: watch the workers, beat, wait for the next scene (a
    /// heartbeat period at most) and serve it. True if a tick was served.
    fn serve_step(
        &mut self,
        node: &iceoryx2::node::Node<ipc::Service>,
        beat: &mut Heartbeater,
        st: &mut ServeState,
    ) -> Result<bool, SupervisorError> {
        self.watch(node);
        if !st.running && self.children.all_ready() {
            st.running = true;
            beat.set_state(WorkerState::Running)?;
            self.notify.ready();
            tracing::info!(prefix = self.cfg.ipc.prefix, "stack running");
        }
        self.notify.alive();
        if self.degraded && beat.beat.state != WorkerState::Degraded as u8 {
            beat.set_state(WorkerState::Degraded)?;
            self.notify
                .status("degraded: a worker was given up; publishing minimal-risk stops");
            tracing::error!(given_up = ?self.children.given_up(), "stack degraded: a worker reached its restart limit; publishing minimal-risk stops only");
        }
        if !self.degraded && st.running && beat.beat.state == WorkerState::Degraded as u8 {
            beat.set_state(WorkerState::Running)?;
            self.notify.status("running");
        }
        beat.tick()?;
        if st.last_forgive.elapsed() > Duration::from_millis(100) {
            self.children.forgive_healthy(
                Duration::from_millis(self.cfg.watchdog.forgive_after_ms),
                self.cfg.watchdog.forgive_after_outputs,
            );
            st.last_forgive = Instant::now();
        }
        let wait = beat.due_in().max(Duration::from_millis(1));
        let until = Instant::now() + wait;
        let Some(scene) = self
            .ports
            .scene
            .receive_until_or(until, crate::sigchld::pending)?
        else {
            if crate::sigchld::take() {
                // A child exited or stopped: the next `watch` replaces it now, not a heartbeat
                // period later (the source's silence is judged on the step after).
                return Ok(false);
            }
            self.source_silent()?;
            return Ok(false);
        };
        // A worker that died during the wait is replaced before this tick needs it, and the
        // tick says so (spawns and clean-ups wait for the next `watch`, between ticks).
        self.replace_failed();
        self.tick(&scene)?;
        // Silence counts from when the supervisor is ready for the next scene: a tick that
        // waited out its deadlines is not the source falling silent.
        if let Some(t) = self.last_tick.as_mut() {
            t.2 = Instant::now();
        }
        Ok(true)
    }

    /// Heartbeats, exits, restarts.
    fn watch(&mut self, node: &iceoryx2::node::Node<ipc::Service>) {
        self.read_heartbeats();
        self.events.clear();
        let mut events = core::mem::take(&mut self.events);
        self.children.check(&mut events, || {
            // Never waits for another process cleaning the same node (that is retried).
            let t = Instant::now();
            let s = node.try_cleanup_dead_nodes();
            tracing::info!(
                cleaned = s.cleanups,
                failed = s.failed_cleanups,
                us = t.elapsed().as_micros() as u64,
                "stale iceoryx2 resources cleaned"
            );
            Cleaned {
                cleaned: s.cleanups as usize,
                failed: s.failed_cleanups as usize,
            }
        });
        let mut restarted = false;
        for e in events.iter() {
            match *e {
                ChildEvent::Died(w) | ChildEvent::Hung(w) | ChildEvent::StartupTimeout(w) => {
                    self.sched.flag_worker(events::WORKER_FAILED, w)
                }
                ChildEvent::GaveUp(w) => {
                    self.sched.flag_worker(events::WORKER_GIVEN_UP, w);
                    self.degraded = true;
                    self.given_up |= 1 << w as u8;
                }
                ChildEvent::Recovered(w) => {
                    self.given_up &= !(1 << w as u8);
                    if self.degraded && self.given_up == 0 {
                        self.degraded = false;
                        self.sched.resume();
                        tracing::warn!(
                            "stack recovered: every worker given up is healthy again; planning"
                        );
                    }
                }
                ChildEvent::Restarted(w) | ChildEvent::Promoted(w) => {
                    self.sched.flag_worker(events::WORKER_RESTARTED, w);
                    restarted = true;
                }
                _ => {}
            }
        }
        if restarted {
            // New publishers: connect to them now rather than on the next receive.
            self.ports.snapshot.update_connections();
            self.ports.verdict.update_connections();
            self.ports.plan.update_connections();
            self.ports.request.update_connections();
        }
        self.events = events;
    }

    /// Replace the workers that exited or are stopped, flagging the tick (see
    /// [`Children::replace_failed`]).
    fn replace_failed(&mut self) {
        self.read_heartbeats();
        let mut seen = core::mem::take(&mut self.events);
        seen.clear();
        self.children.replace_failed(&mut seen);
        self.flag_failed(&seen);
        self.events = seen;
    }

    /// [`receive_matching`] on one of the ports, the children it saw fail flagged on the tick.
    fn receive_from<M: vigil_interfaces::ipc::Message>(
        &mut self,
        port: impl Fn(&Ports) -> &Subscriber<M>,
        deadline: Instant,
        kind: WorkerKind,
        order: impl Fn(&M, &Header) -> core::cmp::Ordering,
    ) -> Result<Option<vigil_interfaces::ipc::Received<M>>, SupervisorError> {
        // The events buffer sized at start: nothing allocated on the tick path.
        let mut seen = core::mem::take(&mut self.events);
        seen.clear();
        let got = receive_matching(
            port(&self.ports),
            deadline,
            (&mut self.children, kind, &mut self.foreign, &mut seen),
            order,
        );
        self.flag_failed(&seen);
        self.events = seen;
        got
    }

    /// Flag the tick with the workers `seen` failing.
    fn flag_failed(&mut self, seen: &[ChildEvent]) {
        for e in seen {
            if let ChildEvent::Died(w) | ChildEvent::Hung(w) = *e {
                self.sched.flag_worker(events::WORKER_FAILED, w);
            }
        }
    }

    /// Record the heartbeats received since the last call.
    fn read_heartbeats(&mut self) {
        while let Ok(Some(s)) = self.ports.heartbeat.try_receive() {
            let hb = *s.payload();
            let t = beat_time(s.user_header());
            let from = publisher_pid(&s);
            drop(s);
            if from == self.own_pid {
                continue;
            }
            match self.children.beat_origin(from) {
                Origin::Ours => {}
                Origin::Reaped => continue,
                Origin::Foreign => {
                    self.foreign.count(Heartbeat::TOPIC, from);
                    continue;
                }
            }
            if let Some(k) = self.children.on_heartbeat(&hb, t, from) {
                tracing::info!(worker = k.name(), "worker ready");
            }
        }
        self.ports.heartbeat.clear_events();
    }

    /// No scene for a while: keep the vehicle supplied with a stop.
    fn source_silent(&mut self) -> Result<(), SupervisorError> {
        let Some((seq, t_ns, at)) = self.last_tick else {
            return Ok(());
        };
        let limit = self.cfg.deadline.source_silence_ms;
        let silent = at.elapsed();
        let t_safe = Duration::from_secs_f64(self.cfg.scheduling.t_safe);
        if limit == 0 || silent < Duration::from_millis(limit) {
            return Ok(());
        }
        // Scene time advances with wall time while the source is silent.
        let now = t_ns + silent.as_nanos() as i64;
        let Some(ego) = self.last_ego else {
            return Ok(());
        };
        self.sched.unchecked_tick(now, &ego);
        let mut h = Header::new(seq, now);
        h.stamp(Stage::SupervisorIn);
        self.publish(&h, now, &ego, None)?;
        self.last_tick = Some((seq, t_ns, at - t_safe.min(silent) + t_safe));
        Ok(())
    }

    fn tick(
        &mut self,
        scene: &vigil_interfaces::ipc::Received<SceneInput>,
    ) -> Result<(), SupervisorError> {
        let mut h = *scene.user_header();
        h.stamp(Stage::SupervisorIn);
        let release = h
            .at(Stage::Source)
            .unwrap_or(h.stamps[Stage::SupervisorIn as usize]);
        // A scene taken from the queue after its whole tick is over (a tick plus the plan
        // deadline after its release: the supervisor was stopped or starved meanwhile) is
        // dropped: every deadline of its tick has passed, its answer would start in a past the
        // vehicle has left (the guard has been braking since the last answer expired), and the
        // scenes behind it are newer. Wall time decides this only with a real-time source
        // (`deadline.source_silence_ms` > 0), never in lockstep.
        let age = h.stamps[Stage::SupervisorIn as usize].saturating_sub(release);
        let expiry = time::secs_to_ns(self.cfg.scheduling.t_safe) as u64
            + self.cfg.deadline.plan_ms * 1_000_000;
        if self.cfg.deadline.source_silence_ms > 0 && age > expiry {
            self.report.scenes_expired += 1;
            tracing::debug!(
                tick = h.seq,
                age_ms = age / 1_000_000,
                "scene expired in the queue; not answered"
            );
            return Ok(());
        }
        let deadline = |ms: u64| deadline_instant(release, ms);
        let s = scene.payload();
        if self.episode != Some(s.episode) {
            // A new episode restarts scene time: nothing of the last one may carry over.
            self.sched.reset();
            self.lost.reset();
            self.episode = Some(s.episode);
            self.last_tick = None;
            self.last_ego = None;
            self.last_out_ns = None;
        }
        // The supervisor checks the scene itself: a NaN ego must never shape a trajectory.
        let scene_ok = validate_scene(&h, s, None).is_ok();
        // A newer scene's time is now (even one earlier than the time the supervisor assumed
        // while the source was silent: the source's clock wins). A scene no newer than the last
        // one (a repeat, a late copy) tells nothing new: it is answered at the start of the last
        // trajectory published, so that answer never starts before the stop the vehicle is on
        // (one re-based 0.4 s before a silence stop started 4 m behind it).
        let newest = h
            .scene_time_ns
            .max(self.last_tick.map_or(i64::MIN, |t| t.1));
        let now = if self.last_tick.is_none_or(|t| h.scene_time_ns > t.1) {
            h.scene_time_ns
        } else {
            newest.max(self.last_out_ns.unwrap_or(i64::MIN))
        };
        let ego = if scene_ok {
            Ego::of(s)
        } else {
            match self.last_ego.or_else(|| Ego::of_rejected(s)) {
                Some(e) => e,
                None => {
                    // The first scene of the drive is unusable, its ego too: there is nowhere to
                    // start a trajectory from (a stop placed anywhere else would steer the
                    // vehicle there). The tick goes unanswered; the vehicle's guard keeps what
                    // it has.
                    tracing::warn!(
                        tick = h.seq,
                        "first scene rejected and its ego unusable: no trajectory"
                    );
                    self.report.scenes_rejected += 1;
                    return Ok(());
                }
            }
        };
        self.last_ego = Some(ego);
        self.last_tick = Some((h.seq, newest, Instant::now()));
        if self.degraded {
            // A worker was given up: nothing is planned or checked any more. The vehicle gets
            // the minimal-risk stop along the last valid path, and every tick says why.
            self.sched
                .flag_workers(events::WORKER_GIVEN_UP, self.given_up);
            if !scene_ok {
                self.sched.flag(events::SCENE_REJECTED);
            }
            self.sched.stop(now, &ego);
            return self.publish(&h, now, &ego, None);
        }
        if !scene_ok {
            self.sched.flag(events::SCENE_REJECTED);
            self.sched.unchecked_tick(now, &ego);
            return self.publish(&h, now, &ego, None);
        }
        // An agent the scene lost is held for the checks below (the watch, the pre-adoption
        // check), and the tick says so.
        let lost = self.lost.update(s, now);
        if lost {
            self.sched.flag(events::AGENT_LOST);
        }

        // The snapshot of this tick.
        let snap = self.receive_from(
            |p| &p.snapshot,
            deadline(self.cfg.deadline.snapshot_ms),
            WorkerKind::Encoder,
            |_, hh| hh.seq.cmp(&h.seq),
        )?;
        let Some(snap) = snap else {
            self.sched.flag(events::SNAPSHOT_DEADLINE_MISS);
            self.deadline_miss(WorkerKind::Encoder);
            self.sched.unchecked_tick(now, &ego);
            return self.publish(&h, now, &ego, None);
        };
        h.merge_stamps(snap.user_header());
        if snap.payload().scene_rejected != 0 {
            drop(snap);
            self.sched.flag(events::SCENE_REJECTED);
            self.sched.unchecked_tick(now, &ego);
            return self.publish(&h, now, &ego, None);
        }
        // The snapshot must describe this tick's scene: an old one under a new sequence number
        // (an encoder replaying) would have the planner and the monitor judge the past.
        let last = HISTORY - 1;
        let snap_scene = &snap.payload().scene;
        if snap_scene.history_time_ns[last] != s.history_time_ns[last]
            || snap_scene.episode != s.episode
        {
            drop(snap);
            self.sched.flag(events::STALE_SNAPSHOT);
            self.sched.unchecked_tick(now, &ego);
            return self.publish(&h, now, &ego, None);
        }
        let probe = expected_probe(snap.payload());
        drop(snap);

        let mut reason = self.sched.plan_reason(now, &ego);
        let mut request = None;
        if let Some(r) = reason {
            request = Some(self.request(&mut h, r)?);
        }
        if self.cfg.scheduling.mode == SchedulingMode::Adaptive && self.cfg.monitor.enabled {
            let v = self.receive_from(
                |p| &p.verdict,
                deadline(self.cfg.deadline.verdict_ms),
                WorkerKind::Monitor,
                |v, _| v.snapshot_seq.cmp(&h.seq),
            )?;
            let mut verdict = v.as_ref().map(|s| *s.payload());
            if let Some(s) = &v {
                h.merge_stamps(s.user_header());
            } else {
                self.sched.flag(events::VERDICT_DEADLINE_MISS);
                self.deadline_miss(WorkerKind::Monitor);
            }
            drop(v);
            if let Some(got) = verdict.as_ref().map(|v| v.probe_agent)
                && got != probe
            {
                // Its checks or its output are stuck: the verdict confirms nothing, and the
                // monitor is replaced.
                tracing::error!(
                    expected = probe,
                    got,
                    "monitor failed its known-answer probe: killed"
                );
                verdict = None;
                self.children.on_faulty(WorkerKind::Monitor);
                self.sched
                    .flag_worker(events::WORKER_FAILED, WorkerKind::Monitor);
            }
            if let Some(r) = self.sched.on_verdict(now, verdict.as_ref())
                && request.is_none()
            {
                reason = Some(r);
                request = Some(self.request(&mut h, r)?);
            }
        }
        let checked = if lost { self.lost.scene() } else { s };
        if let Some(r) = self.sched.on_watch(now, checked)
            && request.is_none()
        {
            reason = Some(r);
            request = Some(self.request(&mut h, r)?);
        }
        match (request, reason) {
            (Some(id), Some(r)) => {
                let p = self.receive_from(
                    |p| &p.plan,
                    deadline(self.cfg.deadline.plan_ms),
                    WorkerKind::Planner,
                    |p, _| p.request_id.cmp(&id),
                )?;
                if let Some(s) = &p {
                    h.merge_stamps(s.user_header());
                } else {
                    self.deadline_miss(WorkerKind::Planner);
                }
                let checked = if lost { self.lost.scene() } else { s };
                let outcome = self.sched.on_plan(
                    now,
                    &ego,
                    checked,
                    r,
                    p.as_ref().map(|s| s.payload()),
                    h.seq,
                );
                // Counted in the run report and flagged in the tick's events; per tick, so debug.
                match outcome {
                    crate::scheduler::PlanOutcome::Invalid(e) => {
                        tracing::debug!(tick = h.seq, "plan rejected: {e}");
                    }
                    crate::scheduler::PlanOutcome::Unsafe(e) => {
                        tracing::debug!(
                            tick = h.seq,
                            "plan refused by the pre-adoption check: {e}"
                        );
                    }
                    _ => {}
                }
            }
            _ => self.sched.without_plan(now, &ego),
        }
        self.publish(&h, now, &ego, reason)
    }

    /// A worker missed its output deadline: if it has exited, or is silent (stalled: killed),
    /// it is replaced now — by its standby, or restarted — within one tick plus its deadline.
    fn deadline_miss(&mut self, kind: WorkerKind) {
        // The beats sent while this tick waited must count: judged on the last beat read before
        // the tick, any worker missing a deadline longer than two periods would look silent.
        self.read_heartbeats();
        // The events buffer sized at start: nothing allocated on the tick path.
        let mut ev = core::mem::take(&mut self.events);
        ev.clear();
        if self.children.on_deadline_miss(kind, &mut ev) {
            tracing::error!(
                worker = kind.name(),
                "worker missed its deadline and is dead or silent: replaced"
            );
            self.sched.flag_worker(events::WORKER_FAILED, kind);
        }
        self.events = ev;
    }

    fn request(&mut self, h: &mut Header, reason: PlanReason) -> Result<u64, SupervisorError> {
        let id = self.next_request;
        self.next_request += 1;
        h.stamp(Stage::RequestOut);
        self.ports.request.publish(h, |r| {
            r.request_id = id;
            r.snapshot_seq = h.seq;
            r.reason = reason as u8;
        })?;
        Ok(id)
    }

    fn publish(
        &mut self,
        h: &Header,
        now: i64,
        ego: &Ego,
        reason: Option<PlanReason>,
    ) -> Result<(), SupervisorError> {
        // Once more before the answer: a worker killed just before the tick is seldom gone
        // at its start (the kernel takes a few ms to tear it down), and the planner is not
        // waited on in most ticks.
        self.replace_failed();
        if self.foreign.pending {
            self.foreign.pending = false;
            self.sched.flag(events::FOREIGN_SAMPLE);
        }
        if core::mem::take(&mut self.ipc_error) {
            self.sched.flag(events::IPC_ERROR);
        }
        let mut sample = self.ports.active.loan(h)?;
        self.sched
            .output(h.seq, now, ego, reason, sample.payload_mut());
        self.last_out_ns = Some(sample.payload().trajectory.t0_ns);
        sample.user_header_mut().stamp(Stage::SupervisorOut);
        self.report.observe(sample.payload());
        self.ports.active.send(sample)?;
        Ok(())
    }
}

/// Receive until a sample of the running `kind` worker for which `order` says `Equal` (older
/// ones, `Less`, are dropped), or until `deadline`. Samples of any other process are ignored:
/// counted in `foreign` unless they are a reaped worker's leftovers. A child that exits or
/// stops meanwhile ([`crate::sigchld`]) is replaced at once (`seen` gets what happened) and the
/// wait goes on: a promoted standby answers the request its primary died on, within the tick.
fn receive_matching<M: vigil_interfaces::ipc::Message>(
    sub: &Subscriber<M>,
    deadline: Instant,
    (children, kind, foreign, seen): (
        &mut Children,
        WorkerKind,
        &mut Foreign,
        &mut Vec<ChildEvent>,
    ),
    order: impl Fn(&M, &Header) -> core::cmp::Ordering,
) -> Result<Option<vigil_interfaces::ipc::Received<M>>, SupervisorError> {
    loop {
        let Some(s) = sub.receive_until_or(deadline, crate::sigchld::pending)? else {
            if crate::sigchld::take() {
                children.replace_failed(seen);
                continue;
            }
            return Ok(None);
        };
        let from = publisher_pid(&s);
        match children.origin(Some(kind), from) {
            Origin::Ours => {}
            Origin::Reaped => continue,
            Origin::Foreign => {
                foreign.count(M::TOPIC, from);
                continue;
            }
        }
        match order(s.payload(), s.user_header()) {
            core::cmp::Ordering::Equal => return Ok(Some(s)),
            core::cmp::Ordering::Less => continue,
            core::cmp::Ordering::Greater => {
                tracing::debug!("a sample from the future; dropping it");
                continue;
            }
        }
    }
}

/// The wall-clock instant `ms` after the monotonic stamp `release_ns`.
fn deadline_instant(release_ns: u64, ms: u64) -> Instant {
    let now = now_ns();
    let target = release_ns + ms * 1_000_000;
    let now_i = Instant::now();
    if target >= now {
        now_i + Duration::from_nanos(target - now)
    } else {
        now_i
            .checked_sub(Duration::from_nanos(now - target))
            .unwrap_or(now_i)
    }
}

/// The monitor's known-answer probe result a snapshot calls for (`SafetyVerdict::probe_agent`):
/// the scene index of its first model agent; without one, [`PROBE_OFFROAD`] when the scene has
/// lanes, else -1.
fn expected_probe(snap: &SceneSnapshot) -> i32 {
    if snap.input.num_agents >= 2 {
        snap.input.agent_index[1]
    } else if !snap.scene.lane_points().is_empty() {
        PROBE_OFFROAD
    } else {
        -1
    }
}
