//! The scene-source side of a running stack: connect to its services under its prefix, wait
//! until it is ready, and drive it in lockstep (publish a `SceneInput`, receive the
//! `ActiveTrajectory` of the same tick).

use std::time::{Duration, Instant};

use thiserror::Error;
use vigil_interfaces::ipc::{Ipc, IpcError, Publisher, Received, Subscriber};
use vigil_interfaces::*;

/// Errors of a stack client.
#[derive(Debug, Error)]
pub enum ClientError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("starting `vigil run`: {0}")]
    Spawn(std::io::Error),
    #[error(
        "the stack under prefix {prefix:?} was not ready within {waited:?} (is the model at model.path?)"
    )]
    NotReady { prefix: String, waited: Duration },
    #[error("the stack exited: {0}")]
    Exited(String),
    #[error(
        "the stack under prefix {prefix} started degraded: a worker never came up and was given up (its log says why); it publishes minimal-risk stops only"
    )]
    StartedDegraded { prefix: String },
    #[error("a stack needs an IPC prefix (StackBuilder::prefix)")]
    NoPrefix,
    #[error("no ActiveTrajectory for tick {tick} within {timeout:?}")]
    NoAnswer { tick: u64, timeout: Duration },
}

/// A lockstep connection to a stack.
pub struct StackClient {
    _node: iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
    scene: Publisher<SceneInput>,
    active: Subscriber<ActiveTrajectory>,
    plans: Subscriber<Plan>,
    verdicts: Subscriber<SafetyVerdict>,
    heartbeat: Subscriber<Heartbeat>,
    recorder: Subscriber<RecorderStatus>,
    prefix: String,
}

impl StackClient {
    /// Connect to the stack under `prefix` (services are created if they don't exist yet, with
    /// the contract's settings, so the client may start first).
    pub fn connect(prefix: &str, name: &str) -> Result<Self, ClientError> {
        let ipc = Ipc::new(prefix)?;
        let node = ipc.node(name)?;
        ipc.create_all(&node)?;
        Ok(Self {
            scene: ipc.publisher(&node)?,
            active: ipc.subscriber(&node)?,
            plans: ipc.subscriber(&node)?,
            verdicts: ipc.subscriber(&node)?,
            heartbeat: ipc.subscriber(&node)?,
            recorder: ipc.subscriber(&node)?,
            _node: node,
            prefix: prefix.to_string(),
        })
    }

    /// Wait until the supervisor reports `Running` (all workers spoke), or `timeout`.
    /// `process` is watched so a stack that dies on start-up fails fast, and a supervisor that
    /// reports `Degraded` first (a worker given up before it ever spoke) fails at once.
    pub fn wait_ready(
        &self,
        timeout: Duration,
        mut process: Option<&mut crate::StackProcess>,
    ) -> Result<(), ClientError> {
        let until = Instant::now() + timeout;
        while Instant::now() < until {
            if let Some(p) = process.as_deref_mut()
                && let Some(s) = p.exited()
            {
                return Err(ClientError::Exited(s.to_string()));
            }
            if let Some(s) = self.heartbeat.receive_timeout(Duration::from_millis(50))?
                && self.readiness(s.payload())?
            {
                return Ok(());
            }
        }
        Err(ClientError::NotReady {
            prefix: self.prefix.clone(),
            waited: timeout,
        })
    }

    /// [`StackClient::wait_ready`] without waiting: whether the supervisor has reported
    /// `Running` by now (heartbeats received so far are consumed).
    pub fn poll_ready(
        &self,
        process: Option<&mut crate::StackProcess>,
    ) -> Result<bool, ClientError> {
        if let Some(p) = process
            && let Some(s) = p.exited()
        {
            return Err(ClientError::Exited(s.to_string()));
        }
        while let Some(s) = self.heartbeat.try_receive()? {
            if self.readiness(s.payload())? {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// Whether heartbeat `hb` says the stack is ready (an error when it started degraded).
    fn readiness(&self, hb: &Heartbeat) -> Result<bool, ClientError> {
        if hb.worker == WorkerKind::Supervisor as u8 && hb.state == WorkerState::Degraded as u8 {
            return Err(ClientError::StartedDegraded {
                prefix: self.prefix.clone(),
            });
        }
        if hb.worker == WorkerKind::Supervisor as u8 && hb.state == WorkerState::Running as u8 {
            // Reconnect the scene publisher to subscribers that appeared meanwhile.
            self.scene.update_connections();
            return Ok(true);
        }
        Ok(false)
    }

    /// Publish `scene` for tick `header.seq` (stamping `Stage::Source`).
    pub fn publish(&self, header: &Header, scene: &SceneInput) -> Result<(), ClientError> {
        // Stamped after the copy, just before the send, as every stage of the stack stamps its
        // output: the hop to the encoder is the transport, not this process's memcpy.
        let mut sample = self.scene.loan(header)?;
        *sample.payload_mut() = *scene;
        sample.user_header_mut().stamp(Stage::Source);
        self.scene.send(sample)?;
        Ok(())
    }

    /// Publish and wait for the `ActiveTrajectory` of the same tick (older ones are dropped).
    pub fn step(
        &self,
        header: &Header,
        scene: &SceneInput,
        timeout: Duration,
    ) -> Result<Received<ActiveTrajectory>, ClientError> {
        self.publish(header, scene)?;
        self.wait_tick(header.seq, timeout)
    }

    /// Wait for the `ActiveTrajectory` of tick `seq`.
    pub fn wait_tick(
        &self,
        seq: u64,
        timeout: Duration,
    ) -> Result<Received<ActiveTrajectory>, ClientError> {
        let until = Instant::now() + timeout;
        loop {
            match self.active.receive_until(until)? {
                Some(a) if a.payload().tick == seq => return Ok(a),
                Some(_) => continue,
                None => return Err(ClientError::NoAnswer { tick: seq, timeout }),
            }
        }
    }

    /// Wait until a recorder (`vigil run --record`) has written the `ActiveTrajectory` of tick
    /// `seq`, at most `timeout`: a lockstep source that records calls this after each step so
    /// that a run faster than real time is recorded whole. `false` on timeout.
    pub fn wait_recorded(&self, seq: u64, timeout: Duration) -> Result<bool, ClientError> {
        let until = Instant::now() + timeout;
        while let Some(s) = self.recorder.receive_until(until)? {
            if s.payload().last_active_tick == seq {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// The next `ActiveTrajectory` of any tick, waiting until `until`.
    pub fn receive_active_until(
        &self,
        until: Instant,
    ) -> Result<Option<Received<ActiveTrajectory>>, ClientError> {
        Ok(self.active.receive_until(until)?)
    }

    /// Plans published since the last call (for plots and reports).
    pub fn drain_plans(&self, mut f: impl FnMut(&Plan)) -> Result<(), ClientError> {
        self.drain_plans_with_header(|_, p| f(p))
    }

    /// Plans published since the last call, with their headers (for `vigil replay`).
    pub fn drain_plans_with_header(
        &self,
        mut f: impl FnMut(&Header, &Plan),
    ) -> Result<(), ClientError> {
        while let Some(p) = self.plans.try_receive()? {
            f(p.user_header(), p.payload());
        }
        Ok(())
    }

    /// Verdicts published since the last call.
    pub fn drain_verdicts(&self, mut f: impl FnMut(&SafetyVerdict)) -> Result<(), ClientError> {
        self.drain_verdicts_with_header(|_, v| f(v))
    }

    /// Verdicts published since the last call, with their headers.
    pub fn drain_verdicts_with_header(
        &self,
        mut f: impl FnMut(&Header, &SafetyVerdict),
    ) -> Result<(), ClientError> {
        while let Some(v) = self.verdicts.try_receive()? {
            f(v.user_header(), v.payload());
        }
        Ok(())
    }

    /// Heartbeats received since the last call.
    pub fn drain_heartbeats(&self, mut f: impl FnMut(&Heartbeat)) -> Result<(), ClientError> {
        while let Some(h) = self.heartbeat.try_receive()? {
            f(h.payload());
        }
        Ok(())
    }
}
