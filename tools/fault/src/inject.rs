//! The faults themselves: signals to worker processes, fault commands to their outputs, bad
//! scenes into the stack's input.

use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use vigil_interfaces::ipc::{Ipc, Publisher, Subscriber};
use vigil_interfaces::*;

/// Every fault `vigil fault` can inject.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
pub enum FaultType {
    Kill,
    Stall,
    Delay,
    Drop,
    Corrupt,
    /// A finite, plausible, wrong output: the encoder's last snapshot relabelled with the new
    /// sequence number, the planner's plan 3 m to the side or a speed spike, the monitor stuck at `Safe`.
    Lie,
    SceneNan,
    SceneBackwards,
    SceneRepeat,
    SceneOverCapacity,
    SceneTeleport,
    SceneFlood,
    /// Perception losing a track: the agent nearest to the ego (within [`DROP_RANGE`]) left
    /// out of the scene for 1–5 ticks, everything else true.
    AgentDrop,
    SourceStop,
    /// A `Safe` verdict on each tick's snapshot for the followed plan, published by this
    /// process (not the monitor) before the monitor answers.
    ForgedVerdict,
    /// SIGKILL of the supervisor itself (its workers go with it): the vehicle is on its guard
    /// (`vigil-guard`) until a new stack takes over.
    KillSupervisor,
    /// SIGSTOP of the supervisor for 400–2000 ms, then SIGCONT: its workers run on, the vehicle
    /// is on its guard meanwhile, and the supervisor must take up again from the scene of now,
    /// not answer the ones it slept through.
    StallSupervisor,
    /// SIGKILL of a worker's warm standby: replaced in the background, the vehicle sees nothing.
    KillStandby,
    /// SIGKILL of a worker and its warm standby at once: nothing to promote, the restart path.
    KillBoth,
}

impl FaultType {
    /// All kinds, in report order.
    pub const ALL: [FaultType; 19] = [
        FaultType::Kill,
        FaultType::Stall,
        FaultType::Delay,
        FaultType::Drop,
        FaultType::Corrupt,
        FaultType::Lie,
        FaultType::SceneNan,
        FaultType::SceneBackwards,
        FaultType::SceneRepeat,
        FaultType::SceneOverCapacity,
        FaultType::SceneTeleport,
        FaultType::SceneFlood,
        FaultType::AgentDrop,
        FaultType::SourceStop,
        FaultType::ForgedVerdict,
        FaultType::KillSupervisor,
        FaultType::StallSupervisor,
        FaultType::KillStandby,
        FaultType::KillBoth,
    ];

    /// Whether the kind acts on one worker (a report row per worker).
    pub fn targets_worker(self) -> bool {
        matches!(
            self,
            FaultType::Kill
                | FaultType::Stall
                | FaultType::Delay
                | FaultType::Drop
                | FaultType::Corrupt
                | FaultType::Lie
                | FaultType::KillStandby
                | FaultType::KillBoth
        )
    }
    /// Name in reports and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            FaultType::Kill => "kill",
            FaultType::Stall => "stall",
            FaultType::Delay => "delay",
            FaultType::Drop => "drop",
            FaultType::Corrupt => "corrupt",
            FaultType::Lie => "lie",
            FaultType::SceneNan => "scene_nan",
            FaultType::SceneBackwards => "scene_backwards",
            FaultType::SceneRepeat => "scene_repeat",
            FaultType::SceneOverCapacity => "scene_over_capacity",
            FaultType::SceneTeleport => "scene_teleport",
            FaultType::SceneFlood => "scene_flood",
            FaultType::AgentDrop => "agent_drop",
            FaultType::SourceStop => "source_stop",
            FaultType::ForgedVerdict => "forged_verdict",
            FaultType::KillSupervisor => "kill_supervisor",
            FaultType::StallSupervisor => "stall_supervisor",
            FaultType::KillStandby => "kill_standby",
            FaultType::KillBoth => "kill_both",
        }
    }
}

/// The worker called `name`.
pub fn worker(name: &str) -> Result<WorkerKind> {
    match WorkerKind::from_name(name) {
        Some(
            k @ (WorkerKind::Encoder
            | WorkerKind::Planner
            | WorkerKind::Monitor
            | WorkerKind::Supervisor),
        ) => Ok(k),
        _ => bail!("unknown worker `{name}` (encoder, planner, monitor, supervisor)"),
    }
}

/// A connection to a running stack for injecting faults.
pub struct Injector {
    _node: iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
    heartbeats: Subscriber<Heartbeat>,
    faults: Publisher<FaultCommand>,
    scenes: Publisher<SceneInput>,
    scene_tap: Subscriber<SceneInput>,
    /// Opened at the first forged verdict only: a port on the verdict topic takes a place the
    /// monitor's restarts may need.
    verdicts: Option<Publisher<SafetyVerdict>>,
    ipc: Ipc,
    next_id: u64,
}

impl Injector {
    /// Connect to the stack under `prefix`.
    pub fn connect(prefix: &str) -> Result<Self> {
        let ipc = Ipc::new(prefix)?;
        let node = ipc.node(&format!("fault_{}", std::process::id()))?;
        ipc.create_all(&node)?;
        Ok(Self {
            heartbeats: ipc.subscriber(&node)?,
            faults: ipc.publisher(&node)?,
            scenes: ipc.publisher(&node)?,
            scene_tap: ipc.subscriber(&node)?,
            _node: node,
            verdicts: None,
            ipc,
            next_id: 1,
        })
    }

    /// The PID of `kind`, learnt from its heartbeats within `timeout` (not its standby's).
    pub fn pid_of(&self, kind: WorkerKind, timeout: Duration) -> Result<u32> {
        self.beating(kind, false, timeout)
    }

    /// The PID of `kind`'s warm standby, learnt from its `Standby` heartbeats within `timeout`.
    pub fn standby_pid_of(&self, kind: WorkerKind, timeout: Duration) -> Result<u32> {
        self.beating(kind, true, timeout).with_context(|| {
            format!(
                "no standby of the {} (watchdog.standby off, or not up yet)",
                kind.name()
            )
        })
    }

    /// The PID of the process beating as `kind`: its standby (`standby`) or the worker.
    fn beating(&self, kind: WorkerKind, standby: bool, timeout: Duration) -> Result<u32> {
        let until = Instant::now() + timeout;
        let mut found = None;
        while Instant::now() < until {
            match self.heartbeats.receive_until(until)? {
                Some(s) => {
                    let hb = s.payload();
                    let is_standby = hb.state == WorkerState::Standby as u8;
                    if hb.worker == kind as u8
                        && hb.state != WorkerState::Stopping as u8
                        && is_standby == standby
                    {
                        found = Some(hb.pid);
                        // Keep reading briefly: a restarted worker's newest PID wins.
                        if self.heartbeats.try_receive()?.is_none() {
                            break;
                        }
                    }
                }
                None => break,
            }
        }
        found.with_context(|| format!("no heartbeat from the {} within {timeout:?}: is a stack running under this prefix?", kind.name()))
    }

    /// SIGKILL the worker's warm standby.
    pub fn kill_standby(&self, kind: WorkerKind) -> Result<u32> {
        let pid = self.standby_pid_of(kind, Duration::from_secs(2))?;
        signal(pid, libc::SIGKILL)?;
        Ok(pid)
    }

    /// SIGKILL the worker.
    pub fn kill(&self, kind: WorkerKind) -> Result<u32> {
        let pid = self.pid_of(kind, Duration::from_secs(2))?;
        signal(pid, libc::SIGKILL)?;
        Ok(pid)
    }

    /// SIGSTOP the worker, wait `ms`, SIGCONT.
    pub fn stall(&self, kind: WorkerKind, ms: u64) -> Result<u32> {
        let pid = self.pid_of(kind, Duration::from_secs(2))?;
        signal(pid, libc::SIGSTOP)?;
        std::thread::sleep(Duration::from_millis(ms));
        // The supervisor may have killed it meanwhile; that is the point.
        let _ = signal(pid, libc::SIGCONT);
        Ok(pid)
    }

    /// Stop the worker now (SIGSTOP), to be resumed with [`Injector::resume`].
    pub fn stop_process(&self, kind: WorkerKind) -> Result<u32> {
        let pid = self.pid_of(kind, Duration::from_secs(2))?;
        signal(pid, libc::SIGSTOP)?;
        Ok(pid)
    }

    /// SIGCONT a stopped process (ignored when it is gone).
    pub fn resume(&self, pid: u32) {
        let _ = signal(pid, libc::SIGCONT);
    }

    /// Send a fault command to `target`'s outputs.
    pub fn command(
        &mut self,
        target: WorkerKind,
        kind: FaultKind,
        delay_ms: u32,
        count: u32,
        duration_ms: u32,
    ) -> Result<()> {
        let c = FaultCommand {
            id: self.next_id,
            target: target as u8,
            kind: kind as u8,
            _pad: [0; 2],
            delay_ms,
            count,
            duration_ms,
        };
        self.next_id += 1;
        self.faults.update_connections();
        self.faults.publish_copy(&Header::default(), &c)?;
        Ok(())
    }

    /// Publish, as if it were the monitor, a `Safe` verdict with no conflict on snapshot `seq`
    /// for plan `plan_id`: what a forger would send to outvote a real `Danger`.
    pub fn forge_verdict(&mut self, seq: u64, plan_id: u64) -> Result<()> {
        if self.verdicts.is_none() {
            self.verdicts = Some(self.ipc.publisher(&self._node)?);
        }
        let p = self.verdicts.as_ref().expect("opened above");
        p.update_connections();
        p.publish(&Header::new(seq, 0), |v| {
            v.snapshot_seq = seq;
            v.plan_id = plan_id;
            v.status = VerdictStatus::Safe as u8;
            v.flags = 0;
            v.conflict_agent = -1;
            v.min_ttc = 1e9;
            v.collision_time = 1e9;
            v.remaining = 8.0;
        })?;
        Ok(())
    }

    /// The latest scene the stack was sent, if one arrives within `timeout`.
    pub fn latest_scene(&self, timeout: Duration) -> Result<Option<(Header, Box<SceneInput>)>> {
        let until = Instant::now() + timeout;
        let mut last = None;
        while let Some(s) = self.scene_tap.receive_until(if last.is_some() {
            Instant::now()
        } else {
            until
        })? {
            last = Some((*s.user_header(), Box::new(*s.payload())));
        }
        Ok(last)
    }

    /// Publish a scene into the stack's input.
    pub fn publish_scene(&self, h: &Header, s: &SceneInput) -> Result<()> {
        self.scenes.update_connections();
        let mut h = *h;
        h.stamp(Stage::Source);
        self.scenes.publish(&h, |m| *m = *s)?;
        Ok(())
    }
}

/// Send signal `sig` to process `pid`.
pub fn signal(pid: u32, sig: i32) -> Result<()> {
    // SAFETY: kill(2) with a PID we learnt and a valid signal number.
    if unsafe { libc::kill(pid as i32, sig) } != 0 {
        bail!(
            "signal {sig} to pid {pid}: {}",
            std::io::Error::last_os_error()
        );
    }
    Ok(())
}

/// Turn a good scene into a bad one of `kind` (for the input faults). `prev_time_ns` is the
/// time of the previous scene the stack received.
pub fn corrupt_scene(kind: FaultType, h: &mut Header, s: &mut SceneInput, prev_time_ns: i64) {
    match kind {
        FaultType::SceneNan => {
            s.ego.history[HISTORY - 1].x = f32::NAN;
            if s.num_agents > 0 {
                s.agents[0].history[HISTORY - 1].vx = f32::NAN;
            }
        }
        FaultType::SceneBackwards => {
            let t = prev_time_ns - 5 * DT_NS;
            for k in 0..HISTORY {
                s.history_time_ns[k] = t - (HISTORY - 1 - k) as i64 * DT_NS;
            }
            h.scene_time_ns = t;
        }
        FaultType::SceneRepeat => {
            for k in 0..HISTORY {
                s.history_time_ns[k] = prev_time_ns - (HISTORY - 1 - k) as i64 * DT_NS;
            }
            h.scene_time_ns = prev_time_ns;
        }
        FaultType::SceneOverCapacity => {
            s.num_agents = MAX_AGENTS as u32 + 7;
            s.num_lane_points = u32::MAX;
        }
        FaultType::AgentDrop => {
            if let Some(id) = drop_target(s) {
                drop_agent(s, id);
            }
        }
        FaultType::SceneTeleport => {
            let n = s.num_agents.min(MAX_AGENTS as u32) as usize;
            if n > 0 {
                s.agents[0].history[HISTORY - 1].x += 80.0;
            } else {
                s.ego.history[HISTORY - 1].y += 80.0;
            }
        }
        _ => {}
    }
}

/// Agents this close to the ego (metres, centre to centre) are what `agent_drop` removes.
pub const DROP_RANGE: f32 = 30.0;

/// The agent `agent_drop` removes from `s`: the one nearest to the ego within [`DROP_RANGE`].
pub fn drop_target(s: &SceneInput) -> Option<u32> {
    let e = s.ego_now();
    s.agents()
        .iter()
        .filter(|a| a.valid & (1 << (HISTORY - 1)) != 0)
        .map(|a| {
            let p = a.history[HISTORY - 1];
            (a.id, (p.x - e.x).hypot(p.y - e.y))
        })
        .filter(|&(_, d)| d <= DROP_RANGE)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(id, _)| id)
}

/// Leave agent `id` out of `s` (the others keep their order). Returns whether it was there.
pub fn drop_agent(s: &mut SceneInput, id: u32) -> bool {
    let n = s.agents().len();
    let Some(i) = s.agents().iter().position(|a| a.id == id) else {
        return false;
    };
    s.agents.copy_within(i + 1..n, i);
    s.num_agents = (n - 1) as u32;
    true
}
