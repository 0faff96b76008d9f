//! The supervisor's workers as child processes: spawn, watch, kill, clean up, restart.
//!
//! A worker is judged dead when its process exits, hung when it has spoken once and then stays
//! silent past the heartbeat timeout (or misses an output deadline with no heartbeat for two
//! periods: a stalled worker is caught within one tick plus its deadline). Start-up is not
//! judged by heartbeats until the worker has spoken once, only by the start-up timeout. A dead
//! or hung worker is killed (SIGKILL), reaped, its iceoryx2 resources cleaned, and restarted
//! after an exponential backoff; after `restart_limit` consecutive failures it is given up and
//! the supervisor reports it (the stack publishes minimal-risk stops). A worker given up is
//! tried again after `watchdog.retry_given_up_ms`; healthy for the forgiveness period, it is
//! not given up any more and the stack plans again.
//!
//! With `watchdog.standby` each worker has a warm spare (model loaded, ports open, heartbeating
//! as `Standby`, publishing nothing): a failed worker is replaced by promoting its spare at
//! once, without backoff, and a new spare starts in the background once the failed process is
//! reaped and cleaned. Without a ready spare the restart path above applies. A spare that dies
//! or hangs is replaced (with the backoff; after `restart_limit` failures in a row the worker
//! goes on without one); it never degrades the stack.
//!
//! A worker stopped by a signal (SIGSTOP: seen in the tick it happens, by `waitid`), or late
//! with its heartbeat by half a period while `/proc` shows it stopped or traced (a debugger), is
//! hung at once: stopped is not starved.
//!
//! Nothing here waits inside a tick: a killed process is reaped when it is gone (the kernel
//! tears a worker with a model and shared memory down in tens of milliseconds on a loaded
//! machine), its resources are cleaned without waiting for another cleaner, and its
//! replacement starts only after both.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use vigil_interfaces::config::WatchdogConfig;
use vigil_interfaces::ipc::port_pid;
use vigil_interfaces::{Heartbeat, Stage, WorkerKind, WorkerState, time::now_ns};

use crate::cpu::{Sample, SchedStat};

/// What the watchdog saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChildEvent {
    /// The process exited (crash or kill from outside).
    Died(WorkerKind),
    /// Spoke once, then went silent: killed.
    Hung(WorkerKind),
    /// Never spoke within the start-up timeout: killed.
    StartupTimeout(WorkerKind),
    /// Restarted after a failure.
    Restarted(WorkerKind),
    /// Replaced by its warm standby after a failure.
    Promoted(WorkerKind),
    /// Spoke for the first time.
    Ready(WorkerKind),
    /// Too many consecutive failures: restarted only after `watchdog.retry_given_up_ms`.
    GaveUp(WorkerKind),
    /// A worker given up has been healthy again for the forgiveness period.
    Recovered(WorkerKind),
}

#[derive(Debug)]
struct Child {
    kind: WorkerKind,
    process: Option<std::process::Child>,
    /// The previous process, killed and not yet reaped: the replacement waits for it.
    dying: Option<std::process::Child>,
    pid: u32,
    /// `pid` as iceoryx2 records it in the ids of the ports the process creates
    /// ([`vigil_interfaces::ipc::proc_pid`]): what a sample's publisher is matched against.
    port_pid: u32,
    spawned: Instant,
    /// Monotonic ns of the last heartbeat sent by this process.
    last_beat_ns: Option<u64>,
    /// When this process first spoke.
    up_since: Option<Instant>,
    /// Outputs this process has published (its heartbeat's `processed`).
    processed: u64,
    consecutive_failures: u32,
    restart_at: Option<Instant>,
    restarts: u32,
    gave_up: bool,
    /// The warm standby, if one runs.
    spare: Option<Spare>,
    /// A spare killed and not yet reaped.
    spare_dying: Option<std::process::Child>,
    /// When to start the next spare.
    spare_at: Option<Instant>,
    /// Spares in a row that died or hung before they were promoted.
    spare_failures: u32,
    /// The running process's scheduler statistics (opened at spawn).
    sched: Option<SchedStat>,
    /// Its statistics when its beat was last fresh: what a silence is judged against.
    mark: Option<Sample>,
}

/// A worker's warm standby.
#[derive(Debug)]
struct Spare {
    process: std::process::Child,
    pid: u32,
    port_pid: u32,
    spawned: Instant,
    /// Monotonic ns of its last `Standby` heartbeat: only a spare that beat is promoted (its
    /// promotion handler is installed by then).
    last_beat_ns: Option<u64>,
    sched: Option<SchedStat>,
}

/// The set of workers of one stack.
pub struct Children {
    exe: PathBuf,
    args: Vec<String>,
    env: Vec<(String, String)>,
    cfg: WatchdogConfig,
    /// Keep a warm standby per worker (`watchdog.standby`).
    standby: bool,
    children: Vec<Child>,
    /// Events raised outside `check` (a give-up, a promotion at a deadline miss), reported by
    /// the next `check`.
    pending: Vec<ChildEvent>,
    /// A worker was reaped since the last complete cleanup of dead iceoryx2 nodes.
    needs_cleanup: bool,
    /// When the pending cleanup was first tried (a restart waits for it at most
    /// [`CLEANUP_PATIENCE`]).
    cleanup_since: Option<Instant>,
    /// Port pids of the last processes reaped (a ring): their leftover samples are stale,
    /// not foreign.
    retired: [u32; RETIRED],
    next_retired: usize,
    /// Deadline misses of a silent worker that was starved of CPU, so not killed.
    starved_misses: u64,
    /// Workers killed at their heartbeat timeout while starved (not counted toward the limit).
    starvation_kills: u64,
}

/// Who published a sample, as far as the supervisor's children tell ([`Children::origin`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    /// The running worker process asked about.
    Ours,
    /// A worker process reaped lately: a stale leftover, dropped quietly.
    Reaped,
    /// No process of this stack: ignored and counted.
    Foreign,
}

/// Reaped processes remembered, so their leftovers are not taken for a stranger's.
const RETIRED: usize = 16;

/// How long a restart waits for the dead worker's resources to be cleaned (another process
/// cleaning the same node makes a try fail) before it starts anyway.
const CLEANUP_PATIENCE: Duration = Duration::from_millis(500);

/// What one try at cleaning dead iceoryx2 nodes did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Cleaned {
    pub cleaned: usize,
    /// Nodes skipped (being cleaned by another process, or not ours to clean).
    pub failed: usize,
}

fn subcommand(kind: WorkerKind) -> &'static str {
    match kind {
        WorkerKind::Encoder => "encoder",
        WorkerKind::Planner => "planner",
        WorkerKind::Monitor => "monitor",
        WorkerKind::Supervisor => "run",
        WorkerKind::Source => "sim",
    }
}

impl Children {
    /// Workers run as `exe <subcommand> args…` with `env` added.
    pub fn new(
        exe: PathBuf,
        args: Vec<String>,
        env: Vec<(String, String)>,
        cfg: WatchdogConfig,
    ) -> Self {
        Self {
            exe,
            args,
            env,
            standby: cfg.standby,
            cfg,
            children: Vec::new(),
            pending: Vec::with_capacity(8),
            needs_cleanup: false,
            cleanup_since: None,
            retired: [0; RETIRED],
            next_retired: 0,
            starved_misses: 0,
            starvation_kills: 0,
        }
    }

    fn start(&self, kind: WorkerKind, standby: bool) -> std::io::Result<std::process::Child> {
        let mut cmd = Command::new(&self.exe);
        if standby {
            cmd.env(vigil_worker::promotion::STANDBY_ENV, "1");
        } else {
            cmd.env_remove(vigil_worker::promotion::STANDBY_ENV);
        }
        cmd.arg(subcommand(kind))
            .args(&self.args)
            .stdin(Stdio::null())
            .stdout(Stdio::null());
        for (k, v) in &self.env {
            cmd.env(k, v);
        }
        // Only the supervisor speaks for a systemd unit.
        for k in crate::notify::ENV {
            cmd.env_remove(k);
        }
        cmd.spawn()
    }

    /// Spawn `kind`.
    pub fn spawn(&mut self, kind: WorkerKind) -> std::io::Result<()> {
        let process = self.start(kind, false)?;
        tracing::info!(worker = kind.name(), pid = process.id(), "spawned");
        let sched = SchedStat::open(process.id());
        self.children.push(Child {
            kind,
            pid: process.id(),
            port_pid: port_pid(process.id()),
            process: Some(process),
            dying: None,
            spawned: Instant::now(),
            last_beat_ns: None,
            up_since: None,
            processed: 0,
            consecutive_failures: 0,
            restart_at: None,
            restarts: 0,
            gave_up: false,
            spare: None,
            spare_dying: None,
            spare_at: None,
            spare_failures: 0,
            sched,
            mark: None,
        });
        Ok(())
    }

    /// Record a heartbeat; returns the worker if it spoke for the first time.
    /// Only a beat published by the running process of the worker it names counts
    /// (`publisher` from [`vigil_interfaces::ipc::publisher_pid`]): a forged or stale beat
    /// keeps no worker alive.
    pub fn on_heartbeat(
        &mut self,
        hb: &Heartbeat,
        sent_ns: u64,
        publisher: u32,
    ) -> Option<WorkerKind> {
        let spare = self.children.iter_mut().find_map(|c| {
            c.spare
                .as_mut()
                .filter(|s| s.port_pid == publisher && s.pid == hb.pid && c.kind as u8 == hb.worker)
                .map(|s| (c.kind, s, &mut c.spare_failures))
        });
        if let Some((kind, s, failures)) = spare {
            if hb.state == WorkerState::Standby as u8 {
                if s.last_beat_ns.is_none() {
                    tracing::info!(worker = kind.name(), pid = s.pid, "standby ready");
                    *failures = 0;
                }
                s.last_beat_ns = Some(s.last_beat_ns.map_or(sent_ns, |t| t.max(sent_ns)));
            }
            return None;
        }
        let c = self.children.iter_mut().find(|c| {
            c.process.is_some()
                && c.port_pid == publisher
                && c.pid == hb.pid
                && c.kind as u8 == hb.worker
        })?;
        let first = c.last_beat_ns.is_none();
        if first {
            c.up_since = Some(Instant::now());
        }
        c.processed = hb.processed;
        c.last_beat_ns = Some(c.last_beat_ns.map_or(sent_ns, |t| t.max(sent_ns)));
        first.then_some(c.kind)
    }

    /// Whether every worker has spoken at least once.
    pub fn all_ready(&self) -> bool {
        // A worker given up before it ever spoke is not ready: the stack never reports
        // `Running` then, only `Degraded` (it publishes minimal-risk stops).
        self.children
            .iter()
            .all(|c| c.last_beat_ns.is_some() && !c.gave_up)
    }

    /// Whether `kind` is up (spoke, not being restarted).
    pub fn is_up(&self, kind: WorkerKind) -> bool {
        self.children
            .iter()
            .any(|c| c.kind == kind && c.process.is_some() && c.last_beat_ns.is_some())
    }

    /// Restarts so far, per worker.
    pub fn restarts(&self) -> Vec<(WorkerKind, u32)> {
        self.children.iter().map(|c| (c.kind, c.restarts)).collect()
    }

    /// Workers that were given up.
    pub fn given_up(&self) -> Vec<WorkerKind> {
        self.children
            .iter()
            .filter(|c| c.gave_up)
            .map(|c| c.kind)
            .collect()
    }

    /// Where a heartbeat from the process `publisher` comes from: as [`Self::origin`], with the
    /// standbys among ours (they beat; they publish nothing else).
    pub fn beat_origin(&self, publisher: u32) -> Origin {
        let spare = self
            .children
            .iter()
            .any(|c| c.spare.as_ref().is_some_and(|s| s.port_pid == publisher));
        if spare {
            Origin::Ours
        } else {
            self.origin(None, publisher)
        }
    }

    /// Where a sample from the process `publisher` ([`vigil_interfaces::ipc::publisher_pid`])
    /// comes from: the running process of `kind` (of any worker when `None`), a worker reaped
    /// lately (its leftovers), or anyone else — a stray tool, another stack — whose outputs
    /// are not taken.
    pub fn origin(&self, kind: Option<WorkerKind>, publisher: u32) -> Origin {
        let ours = self.children.iter().any(|c| {
            kind.is_none_or(|k| c.kind == k) && c.process.is_some() && c.port_pid == publisher
        });
        if ours {
            Origin::Ours
        } else if publisher != 0 && self.retired.contains(&publisher) {
            Origin::Reaped
        } else {
            Origin::Foreign
        }
    }

    /// PID of the running process of `kind`.
    pub fn pid(&self, kind: WorkerKind) -> Option<u32> {
        self.children
            .iter()
            .find(|c| c.kind == kind && c.process.is_some())
            .map(|c| c.pid)
    }

    /// Deadline misses of a silent worker spared because it was starved of CPU, and workers
    /// killed at their heartbeat timeout while starved.
    pub fn starvation(&self) -> (u64, u64) {
        (self.starved_misses, self.starvation_kills)
    }

    /// Whether child `i`'s process has been starved of CPU since its beat was last fresh
    /// ([`crate::cpu::starved`]). False when nothing tells (no schedstat, no mark yet).
    fn starved(&self, i: usize, now: u64) -> bool {
        let c = &self.children[i];
        match (&c.sched, c.mark) {
            (Some(s), Some(m)) => s.read(now).is_some_and(|n| crate::cpu::starved(m, n)),
            _ => false,
        }
    }

    /// `kind` missed an output deadline: if it exited, it is replaced now; if `/proc` shows it
    /// stopped, or it has not beaten for two periods without being starved of CPU, it is hung
    /// (killed and replaced). A silent worker that was starved is left to its heartbeat timeout:
    /// the tick falls back, and a restart would only add load. Returns true if it was replaced.
    pub fn on_deadline_miss(&mut self, kind: WorkerKind, events: &mut Vec<ChildEvent>) -> bool {
        let period_ns = self.cfg.heartbeat_period_ms * 2_000_000;
        let now = now_ns();
        let Some(i) = self.running(kind) else {
            return false;
        };
        // Dead already: replaced now, not at the next check.
        if self.reap_exited(i, events) {
            return true;
        }
        // Silent for two periods, or stopped (SIGSTOP, a debugger: not starved, and never
        // going to answer in time).
        let c = &self.children[i];
        let quiet_ms = c.last_beat_ns.map(|t| now.saturating_sub(t) / 1_000_000);
        let stopped = signal_stopped(c.pid) || proc_stopped(c.pid);
        let silent = quiet_ms.is_some_and(|ms| ms * 1_000_000 > period_ns) || stopped;
        if silent && !stopped && self.starved(i, now) {
            self.starved_misses += 1;
            // On an overloaded machine this may be every tick: the 1st, 2nd, 4th, 8th… are logged.
            if self.starved_misses.is_power_of_two() {
                tracing::warn!(
                    worker = kind.name(),
                    silent_ms = quiet_ms,
                    misses = self.starved_misses,
                    "worker missed its deadline starved of CPU; not killed (its heartbeat timeout still applies)"
                );
            }
            return false;
        }
        if silent {
            tracing::error!(
                worker = kind.name(),
                silent_ms = quiet_ms,
                stopped,
                "worker missed its deadline silent or stopped; killing it"
            );
            self.fail(i, true);
            events.push(ChildEvent::Hung(kind));
        }
        silent
    }

    /// `kind` answered wrongly what it must know (the monitor's known-answer probe): it is
    /// faulty although alive; killed and restarted like a hung worker. Returns false when no
    /// process of `kind` runs.
    pub fn on_faulty(&mut self, kind: WorkerKind) -> bool {
        let Some(i) = self.running(kind) else {
            return false;
        };
        self.fail(i, true);
        true
    }

    /// If child `i`'s process has exited: reaped, logged with its status, replaced (promoted
    /// standby or restart). Nothing else (no spawn, no cleanup): cheap enough for inside a tick.
    fn reap_exited(&mut self, i: usize, events: &mut Vec<ChildEvent>) -> bool {
        let Some(p) = self.children[i].process.as_mut() else {
            return false;
        };
        let status = match p.try_wait() {
            Ok(None) => return false,
            Ok(Some(s)) => s.to_string(),
            Err(e) => format!("unknown ({e})"),
        };
        let pid = p.id();
        let kind = self.children[i].kind;
        tracing::error!(worker = kind.name(), pid, %status, "worker died");
        self.fail(i, false);
        events.push(ChildEvent::Died(kind));
        true
    }

    /// Replace every worker that has exited or is stopped (reaped or killed; promoted or
    /// scheduled for restart), and nothing more: for inside a tick, where a spawn or a cleanup
    /// would delay it. `/proc` is read only for a worker whose beat is late.
    pub fn replace_failed(&mut self, events: &mut Vec<ChildEvent>) {
        let now = now_ns();
        for i in 0..self.children.len() {
            if self.reap_exited(i, events) {
                continue;
            }
            if self.stopped(i, now) {
                let kind = self.children[i].kind;
                tracing::error!(worker = kind.name(), "worker stopped; killing it");
                self.fail(i, true);
                events.push(ChildEvent::Hung(kind));
            }
        }
    }

    /// Whether child `i`'s running process is stopped: by a signal (SIGSTOP, SIGTSTP), seen at
    /// once with one non-allocating `waitid` per call; or by a debugger, seen in `/proc` once
    /// its beat is late by half a period. Hung either way, not starved: a stopped process
    /// runs no more until someone continues it.
    fn stopped(&self, i: usize, now: u64) -> bool {
        let c = &self.children[i];
        if c.process.is_none() {
            return false;
        }
        if signal_stopped(c.pid) {
            return true;
        }
        let late_ns = self.cfg.heartbeat_period_ms * 1_500_000;
        c.last_beat_ns
            .is_some_and(|t| now.saturating_sub(t) > late_ns)
            && proc_stopped(c.pid)
    }

    /// Index of the running process of `kind`.
    fn running(&self, kind: WorkerKind) -> Option<usize> {
        self.children
            .iter()
            .position(|c| c.kind == kind && c.process.is_some())
    }

    /// The restart delay after `failures` failures in a row.
    fn backoff(&self, failures: u32) -> Duration {
        let ms = self
            .cfg
            .restart_backoff_ms
            .saturating_mul(1 << failures.saturating_sub(1).min(16))
            .min(self.cfg.restart_backoff_max_ms);
        Duration::from_millis(ms)
    }

    /// Remember a process's ports as a reaped worker's: its leftovers are stale, not foreign.
    fn retire(&mut self, port_pid: u32) {
        self.retired[self.next_retired % RETIRED] = port_pid;
        self.next_retired += 1;
    }

    /// Child `i` failed: killed if `kill`, replaced by its spare or restarted after the backoff.
    fn fail(&mut self, i: usize, kill: bool) {
        self.fail_counted(i, kill, true)
    }

    /// [`Self::fail`]; a failure not `counted` (a starved worker killed) does not count toward
    /// the restart limit.
    fn fail_counted(&mut self, i: usize, kill: bool, counted: bool) {
        let limit = self.cfg.restart_limit;
        let backoff = self.backoff(self.children[i].consecutive_failures + 1);
        let c = &mut self.children[i];
        if let Some(mut p) = c.process.take() {
            if kill {
                // SIGKILL only: reaped by `check` once the kernel has torn it down.
                let _ = p.kill();
            }
            c.dying = Some(p);
            let port = c.port_pid;
            self.retire(port);
        }
        let c = &mut self.children[i];
        c.last_beat_ns = None;
        c.up_since = None;
        c.processed = 0;
        c.sched = None;
        c.mark = None;
        if counted {
            c.consecutive_failures += 1;
        }
        if c.consecutive_failures > limit {
            let retry = self.cfg.retry_given_up_ms;
            c.restart_at = (retry > 0).then(|| Instant::now() + Duration::from_millis(retry));
            if c.gave_up {
                tracing::warn!(
                    worker = c.kind.name(),
                    retry_ms = retry,
                    "a worker given up failed again on its retry"
                );
            } else {
                c.gave_up = true;
                self.pending.push(ChildEvent::GaveUp(c.kind));
                tracing::error!(
                    worker = c.kind.name(),
                    failures = c.consecutive_failures,
                    retry_ms = retry,
                    "restart limit reached; giving up on the worker (tried again after retry_ms; 0: never)"
                );
            }
        } else {
            c.restart_at = Some(Instant::now() + backoff);
            if self.promote(i) {
                return;
            }
            tracing::warn!(
                worker = self.children[i].kind.name(),
                backoff_ms = backoff.as_millis() as u64,
                "worker failed; restarting after backoff"
            );
        }
    }

    /// Put child `i`'s spare in the failed worker's place and tell it so. False (the restart
    /// path) when it has none, it has not beaten yet, or it is gone.
    fn promote(&mut self, i: usize) -> bool {
        let c = &mut self.children[i];
        let Some(mut s) = c.spare.take_if(|s| s.last_beat_ns.is_some()) else {
            return false;
        };
        // SAFETY: signalling a child we own and have not reaped (`try_wait` says it runs).
        let told = matches!(s.process.try_wait(), Ok(None))
            && unsafe { libc::kill(s.pid as i32, vigil_worker::promotion::PROMOTE_SIGNAL) } == 0;
        if !told {
            // Gone: reaped by `try_wait`, or left to the spare checks.
            tracing::warn!(worker = c.kind.name(), "standby gone; restarting instead");
            let _ = s.process.kill();
            c.spare_dying = Some(s.process);
            let port = s.port_pid;
            self.retire(port);
            return false;
        }
        tracing::warn!(
            worker = c.kind.name(),
            pid = s.pid,
            "worker failed; standby promoted"
        );
        c.pid = s.pid;
        c.port_pid = s.port_pid;
        c.sched = s.sched;
        c.mark = None;
        c.process = Some(s.process);
        c.spawned = s.spawned;
        c.last_beat_ns = s.last_beat_ns;
        c.up_since = Some(Instant::now());
        c.restart_at = None;
        c.restarts += 1;
        self.pending.push(ChildEvent::Promoted(c.kind));
        true
    }

    /// Watch the spares: a dead or silent one is replaced (with the backoff); a worker that is
    /// up and has none gets one once nothing of a failed process is left to clean.
    fn check_spares(&mut self, now: u64) {
        let timeout_ns = self.cfg.heartbeat_timeout_ms * 1_000_000;
        let startup = Duration::from_millis(self.cfg.startup_timeout_ms);
        let limit = self.cfg.restart_limit;
        for i in 0..self.children.len() {
            let c = &mut self.children[i];
            if let Some(p) = c.spare_dying.as_mut()
                && !matches!(p.try_wait(), Ok(None))
            {
                c.spare_dying = None;
                self.needs_cleanup = true;
            }
            let Some(sp) = c.spare.as_mut() else { continue };
            let exited = !matches!(sp.process.try_wait(), Ok(None));
            let silent = signal_stopped(sp.pid)
                || match sp.last_beat_ns {
                    Some(t) => now.saturating_sub(t) > timeout_ns,
                    None => sp.spawned.elapsed() > startup,
                };
            if !exited && !silent {
                continue;
            }
            let mut sp = c.spare.take().expect("checked above");
            tracing::warn!(
                worker = c.kind.name(),
                pid = sp.pid,
                exited,
                "standby failed; replacing it"
            );
            c.spare_failures += 1;
            if exited {
                self.needs_cleanup = true;
            } else {
                let _ = sp.process.kill();
                c.spare_dying = Some(sp.process);
            }
            if c.spare_failures > limit {
                tracing::error!(
                    worker = c.kind.name(),
                    failures = c.spare_failures,
                    "standby restart limit reached; going on without a standby"
                );
            }
            let port = sp.port_pid;
            let delay = self.backoff(self.children[i].spare_failures);
            self.children[i].spare_at = Some(Instant::now() + delay);
            self.retire(port);
        }
        for i in 0..self.children.len() {
            let c = &self.children[i];
            let wanted = self.standby
                && !c.gave_up
                && c.spare.is_none()
                && c.spare_failures <= limit
                && c.process.is_some()
                && c.last_beat_ns.is_some();
            if !wanted {
                continue;
            }
            let due = c.spare_at.is_none_or(|t| Instant::now() >= t)
                && c.dying.is_none()
                && c.spare_dying.is_none()
                && !self.needs_cleanup;
            if !due {
                continue;
            }
            let kind = c.kind;
            match self.start(kind, true) {
                Ok(p) => {
                    let pid = p.id();
                    tracing::info!(worker = kind.name(), pid, "standby spawned");
                    let c = &mut self.children[i];
                    c.spare_at = None;
                    c.spare = Some(Spare {
                        pid: p.id(),
                        port_pid: port_pid(p.id()),
                        process: p,
                        spawned: Instant::now(),
                        last_beat_ns: None,
                        sched: SchedStat::open(pid),
                    });
                }
                Err(e) => {
                    tracing::error!(worker = kind.name(), "spawning a standby failed: {e}");
                    let delay = self.backoff(self.children[i].spare_failures + 1);
                    let c = &mut self.children[i];
                    c.spare_failures += 1;
                    c.spare_at = Some(Instant::now() + delay);
                }
            }
        }
    }

    /// Check every worker: exits, silence, start-up timeouts, due restarts. `cleanup` is called
    /// after a failed worker was reaped and before its replacement starts, to remove its stale
    /// iceoryx2 resources; it must not wait, and is called again on the next check while it
    /// reports nodes it could not clean (up to [`CLEANUP_PATIENCE`]).
    pub fn check(&mut self, events: &mut Vec<ChildEvent>, mut cleanup: impl FnMut() -> Cleaned) {
        let now = now_ns();
        let timeout_ns = self.cfg.heartbeat_timeout_ms * 1_000_000;
        let period_ns = self.cfg.heartbeat_period_ms * 1_000_000;
        let startup = Duration::from_millis(self.cfg.startup_timeout_ms);
        for i in 0..self.children.len() {
            let kind = self.children[i].kind;
            if self.reap_exited(i, events) {
                continue;
            }
            let c = &self.children[i];
            if c.process.is_some() {
                match c.last_beat_ns {
                    Some(t) if self.stopped(i, now) => {
                        tracing::error!(
                            worker = kind.name(),
                            silent_ms = now.saturating_sub(t) / 1_000_000,
                            "worker stopped; killing it"
                        );
                        self.fail(i, true);
                        events.push(ChildEvent::Hung(kind));
                    }
                    Some(t) if now.saturating_sub(t) > timeout_ns => {
                        let starved = self.starved(i, now);
                        tracing::error!(
                            worker = kind.name(),
                            silent_ms = now.saturating_sub(t) / 1_000_000,
                            starved,
                            "worker hung; killing it"
                        );
                        if starved {
                            self.starvation_kills += 1;
                        }
                        self.fail_counted(i, true, !starved);
                        events.push(ChildEvent::Hung(kind));
                    }
                    // A fresh beat: mark the scheduler's figures, at most once a period (two
                    // `pread`s; `check` runs at every tick and beat).
                    Some(t)
                        if now.saturating_sub(t) <= period_ns
                            && c.mark
                                .is_none_or(|m| now.saturating_sub(m.at_ns) > period_ns) =>
                    {
                        let m = c.sched.as_ref().and_then(|s| s.read(now));
                        self.children[i].mark = m.or(self.children[i].mark);
                    }
                    None if c.spawned.elapsed() > startup => {
                        tracing::error!(
                            worker = kind.name(),
                            "worker did not start in time; killing it"
                        );
                        self.fail(i, true);
                        events.push(ChildEvent::StartupTimeout(kind));
                    }
                    _ => {}
                }
            }
        }
        for c in &mut self.children {
            if let Some(p) = c.dying.as_mut()
                && !matches!(p.try_wait(), Ok(None))
            {
                c.dying = None;
                self.needs_cleanup = true;
            }
        }
        if self.needs_cleanup {
            let since = *self.cleanup_since.get_or_insert_with(Instant::now);
            let r = cleanup();
            if r.failed == 0 || since.elapsed() >= CLEANUP_PATIENCE {
                self.needs_cleanup = false;
                self.cleanup_since = None;
            }
        }
        events.append(&mut self.pending);
        for i in 0..self.children.len() {
            let c = &self.children[i];
            let due = c.restart_at.is_some_and(|t| Instant::now() >= t)
                && c.dying.is_none()
                && !self.needs_cleanup;
            if !due {
                continue;
            }
            let kind = self.children[i].kind;
            match self.start(kind, false) {
                Ok(p) => {
                    let c = &mut self.children[i];
                    tracing::info!(worker = kind.name(), pid = p.id(), "restarted");
                    c.sched = SchedStat::open(p.id());
                    c.mark = None;
                    c.pid = p.id();
                    c.port_pid = port_pid(p.id());
                    c.process = Some(p);
                    c.spawned = Instant::now();
                    c.restart_at = None;
                    c.restarts += 1;
                    events.push(ChildEvent::Restarted(kind));
                }
                Err(e) => {
                    tracing::error!(worker = kind.name(), "restart failed: {e}");
                    self.fail(i, false);
                }
            }
        }
        self.check_spares(now);
    }

    /// A worker that has been up for `healthy_for` since it first spoke, or has published
    /// `outputs` outputs (0: not counted), forgets its failures: the restart limit counts a
    /// crash loop, not faults far apart. A worker given up and retried that is healthy so is
    /// not given up any more ([`ChildEvent::Recovered`], reported by the next `check`).
    pub fn forgive_healthy(&mut self, healthy_for: Duration, outputs: u64) {
        for c in &mut self.children {
            let served = outputs > 0 && c.processed >= outputs;
            if c.process.is_some()
                && (served || c.up_since.is_some_and(|t| t.elapsed() >= healthy_for))
            {
                c.consecutive_failures = 0;
                if c.gave_up {
                    c.gave_up = false;
                    tracing::warn!(
                        worker = c.kind.name(),
                        pid = c.pid,
                        "a worker given up is healthy again"
                    );
                    self.pending.push(ChildEvent::Recovered(c.kind));
                }
            }
        }
    }

    /// Stop every worker and standby: SIGTERM, wait up to `grace`, then SIGKILL; reap all.
    pub fn shutdown(&mut self, grace: Duration) {
        for c in &mut self.children {
            if let Some(mut p) = c.spare_dying.take() {
                let _ = p.wait();
            }
            if let Some(s) = c.spare.take() {
                // Stopped like the workers (and killed after the grace like them).
                c.spare_dying = Some(s.process);
                if let Some(p) = &c.spare_dying {
                    // SAFETY: sending a signal to a child we own.
                    unsafe { libc::kill(p.id() as i32, libc::SIGTERM) };
                }
            }
            if let Some(p) = &c.process {
                // SAFETY: sending a signal to a child we own.
                unsafe { libc::kill(p.id() as i32, libc::SIGTERM) };
            }
        }
        let until = Instant::now() + grace;
        for c in &mut self.children {
            if let Some(mut p) = c.dying.take() {
                let _ = p.wait();
            }
            let spare = c.spare_dying.take();
            for mut p in c.process.take().into_iter().chain(spare) {
                loop {
                    match p.try_wait() {
                        Ok(Some(_)) | Err(_) => break,
                        Ok(None) if Instant::now() >= until => {
                            tracing::warn!(
                                worker = c.kind.name(),
                                "did not stop on SIGTERM; killing"
                            );
                            let _ = p.kill();
                            let _ = p.wait();
                            break;
                        }
                        Ok(None) => std::thread::sleep(Duration::from_millis(5)),
                    }
                }
            }
        }
    }
}

/// Whether our child `pid` is stopped by a signal now. `WNOWAIT` leaves the state for the next
/// call (and for nobody else: `std`'s `try_wait` does not ask for stops), `WSTOPPED` alone
/// never reaps an exited child. One syscall, no allocation: cheap enough for every tick.
fn signal_stopped(pid: u32) -> bool {
    // SAFETY: `siginfo_t` is plain data; all zeros is a valid value.
    let mut info: libc::siginfo_t = unsafe { core::mem::zeroed() };
    // SAFETY: `info` is a valid out-pointer; `waitid` on a pid that is not our child fails.
    let r = unsafe {
        libc::waitid(
            libc::P_PID,
            pid as libc::id_t,
            &mut info,
            libc::WSTOPPED | libc::WNOHANG | libc::WNOWAIT,
        )
    };
    // SAFETY: `waitid` filled `info` (with `WNOHANG` and no change: `si_pid` 0).
    r == 0 && unsafe { info.si_pid() } == pid as i32 && info.si_code == libc::CLD_STOPPED
}

/// Whether `/proc` shows `pid` stopped (`T`) or stopped by a debugger (`t`). Allocates: for a
/// worker already late, never per tick.
fn proc_stopped(pid: u32) -> bool {
    proc_state(pid).is_some_and(|s| s == b'T' || s == b't')
}

/// The state letter `/proc/<pid>/stat` shows (`R`, `S`, `D`, `T` stopped, `t` traced, `Z`…).
/// Read only for a worker whose beat is already late, never per tick.
fn proc_state(pid: u32) -> Option<u8> {
    let stat = std::fs::read(format!("/proc/{pid}/stat")).ok()?;
    // The command name may hold spaces and parentheses: the state follows the last ')'.
    let end = stat.iter().rposition(|&b| b == b')')?;
    stat.get(end + 2).copied()
}

/// The send time of a heartbeat from its header (the receive time when absent).
pub fn beat_time(h: &vigil_interfaces::Header) -> u64 {
    h.at(Stage::Source).unwrap_or_else(now_ns)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::process::ExitStatusExt;

    #[test]
    fn proc_state_tells_a_stopped_process_from_a_running_one() {
        let mut child = Command::new("sleep").arg("30").spawn().unwrap();
        let pid = child.id();
        let until = Instant::now() + Duration::from_secs(5);
        while proc_state(pid) != Some(b'S') && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(proc_state(pid), Some(b'S'), "sleep(1) asleep");
        // SAFETY: signalling a child we own.
        unsafe { libc::kill(pid as i32, libc::SIGSTOP) };
        let until = Instant::now() + Duration::from_secs(5);
        while proc_state(pid) != Some(b'T') && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        let stopped = proc_state(pid);
        // SAFETY: as above.
        unsafe { libc::kill(pid as i32, libc::SIGCONT) };
        let until = Instant::now() + Duration::from_secs(5);
        while proc_state(pid) != Some(b'S') && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        let resumed = proc_state(pid);
        let _ = child.kill();
        let _ = child.wait();
        assert_eq!(stopped, Some(b'T'));
        assert_eq!(resumed, Some(b'S'), "sleep(1) asleep again after SIGCONT");
        assert_eq!(proc_state(pid), None, "reaped: no /proc entry");
    }

    /// The per-tick check: true while stopped (and again: the state is not consumed), false
    /// once continued, and a killed child is still reaped by `std` (nothing was taken from it).
    #[test]
    fn signal_stopped_sees_a_stop_without_consuming_it_or_the_exit() {
        let mut child = Command::new("sleep").arg("30").spawn().unwrap();
        let pid = child.id();
        let wait_for = |want: bool| {
            let until = Instant::now() + Duration::from_secs(5);
            while signal_stopped(pid) != want && Instant::now() < until {
                std::thread::sleep(Duration::from_millis(2));
            }
            signal_stopped(pid)
        };
        let before = signal_stopped(pid);
        // SAFETY: signalling a child we own.
        unsafe { libc::kill(pid as i32, libc::SIGSTOP) };
        let stopped = wait_for(true);
        let again = signal_stopped(pid);
        let state = proc_state(pid);
        // SAFETY: as above.
        unsafe { libc::kill(pid as i32, libc::SIGCONT) };
        let continued = wait_for(false);
        let _ = child.kill();
        let status = child.wait().unwrap();
        assert!(!before, "a sleeping child is not stopped");
        assert!(stopped && again, "SIGSTOP seen, and seen again");
        assert_eq!(state, Some(b'T'), "/proc agrees");
        assert!(!continued, "SIGCONT seen");
        assert_eq!(
            status.signal(),
            Some(libc::SIGKILL),
            "reaped by std: {status:?}"
        );
        assert!(!signal_stopped(pid), "a reaped pid is nobody's");
    }
}
