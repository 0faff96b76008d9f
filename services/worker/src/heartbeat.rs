//! Periodic heartbeats: liveness plus counters, read by the supervisor's watchdog.

use std::time::{Duration, Instant};

use vigil_interfaces::ipc::{IpcError, Publisher};
use vigil_interfaces::{Header, Heartbeat, Stage, WorkerKind, WorkerState};

/// Publishes a `Heartbeat` at most every `period`.
pub struct Heartbeater {
    publisher: Publisher<Heartbeat>,
    period: Duration,
    last: Option<Instant>,
    /// The counters sent with each heartbeat; the worker updates them.
    pub beat: Heartbeat,
}

impl Heartbeater {
    /// A heartbeater for `worker` publishing on `publisher`.
    pub fn new(publisher: Publisher<Heartbeat>, worker: WorkerKind, period: Duration) -> Self {
        let beat = Heartbeat {
            worker: worker as u8,
            state: WorkerState::Starting as u8,
            pid: std::process::id(),
            ..Default::default()
        };
        Self {
            publisher,
            period,
            last: None,
            beat,
        }
    }

    /// Set the reported state and send immediately.
    pub fn set_state(&mut self, state: WorkerState) -> Result<(), IpcError> {
        self.beat.state = state as u8;
        self.send()
    }

    /// Send if a period has passed since the last heartbeat.
    pub fn tick(&mut self) -> Result<(), IpcError> {
        if self.last.is_none_or(|t| t.elapsed() >= self.period) {
            self.send()?;
        }
        Ok(())
    }

    /// Time until the next heartbeat is due (for choosing wait timeouts).
    pub fn due_in(&self) -> Duration {
        self.last
            .map_or(Duration::ZERO, |t| self.period.saturating_sub(t.elapsed()))
    }

    fn send(&mut self) -> Result<(), IpcError> {
        // The send time travels in the header, so the watchdog judges when a beat was sent, not
        // when it happened to read it.
        let mut h = Header::default();
        h.stamp(Stage::Source);
        self.publisher.publish_copy(&h, &self.beat)?;
        self.last = Some(Instant::now());
        Ok(())
    }
}
