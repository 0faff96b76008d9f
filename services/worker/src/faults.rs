//! Fault commands a worker obeys on its own outputs: delay, drop, corrupt, lie — for `vigil
//! fault`. Compiled in only with the `fault-injection` feature (the tools' build); the vehicle
//! build (`--no-default-features` of the `vigil` binary) creates no fault service and every
//! output passes.
//!
//! The handler is polled once per output; while no fault is active it costs one non-blocking
//! receive per poll. A command is bounded: a delay of at most [`MAX_DELAY_MS`], and a command
//! with neither a count nor a duration is refused (it would last forever).

use std::time::{Duration, Instant};

use vigil_interfaces::ipc::Subscriber;
use vigil_interfaces::{FaultCommand, FaultKind, WorkerKind};

/// What to do with the output about to be published.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputFault {
    /// Publish normally.
    Pass,
    /// Do not publish it.
    Drop,
    /// Publish garbage (NaN in every word).
    Corrupt,
    /// Publish something finite and plausible but wrong (the encoder: the last good scene's
    /// snapshot under the new header; the planner: its plan 3 m to the side or a speed spike; the monitor:
    /// `Safe` whatever it found).
    Lie,
}

/// Longest delay a command may ask for, ms.
pub const MAX_DELAY_MS: u32 = 5_000;

#[derive(Debug, Clone, Copy)]
struct Active {
    kind: FaultKind,
    delay: Duration,
    remaining: u32,
    until: Option<Instant>,
}

/// Receives `FaultCommand`s addressed to this worker and applies them.
pub struct FaultHandler {
    me: WorkerKind,
    /// `None`: built without fault injection, or disabled.
    subscriber: Option<Subscriber<FaultCommand>>,
    active: Option<Active>,
    /// Faults applied so far (for heartbeats and tests).
    pub applied: u64,
}

impl FaultHandler {
    /// A handler for worker `me` obeying the commands `subscriber` receives.
    #[cfg(feature = "fault-injection")]
    pub fn new(me: WorkerKind, subscriber: Subscriber<FaultCommand>) -> Self {
        Self {
            me,
            subscriber: Some(subscriber),
            active: None,
            applied: 0,
        }
    }

    /// A handler that obeys nothing (the vehicle build).
    pub fn disabled(me: WorkerKind) -> Self {
        Self {
            me,
            subscriber: None,
            active: None,
            applied: 0,
        }
    }

    /// Read pending commands.
    pub fn poll(&mut self) {
        let Some(sub) = self.subscriber.as_ref() else {
            return;
        };
        while let Ok(Some(s)) = sub.try_receive() {
            let c = *s.payload();
            if c.target != self.me as u8 {
                continue;
            }
            let Ok(kind) = FaultKind::try_from(c.kind) else {
                tracing::warn!(kind = c.kind, "ignoring a fault command of unknown kind");
                continue;
            };
            if kind == FaultKind::Clear {
                self.active = None;
                continue;
            }
            if c.count == 0 && c.duration_ms == 0 {
                tracing::warn!(fault = kind.name(), "ignoring a fault command without end");
                continue;
            }
            tracing::warn!(
                fault = kind.name(),
                delay_ms = c.delay_ms,
                count = c.count,
                duration_ms = c.duration_ms,
                "fault injected"
            );
            self.active = Some(Active {
                kind,
                delay: Duration::from_millis(c.delay_ms.min(MAX_DELAY_MS) as u64),
                remaining: if c.count == 0 { u32::MAX } else { c.count },
                until: (c.duration_ms > 0)
                    .then(|| Instant::now() + Duration::from_millis(c.duration_ms as u64)),
            });
        }
        sub.clear_events();
    }

    /// Drop pending commands and any active fault, without applying or logging them: a standby
    /// is not the worker the commands are addressed to until it is promoted.
    pub fn discard(&mut self) {
        if let Some(sub) = self.subscriber.as_ref() {
            while let Ok(Some(_)) = sub.try_receive() {}
            sub.clear_events();
        }
        self.active = None;
    }

    /// Bit mask of the active fault kinds (for heartbeats).
    pub fn active_mask(&self) -> u32 {
        self.active.map_or(0, |a| 1 << a.kind as u32)
    }

    /// Decide the fate of the next output; sleeps for a `Delay` fault.
    pub fn on_output(&mut self) -> OutputFault {
        self.poll();
        let Some(mut a) = self.active else {
            return OutputFault::Pass;
        };
        if a.until.is_some_and(|u| Instant::now() >= u) || a.remaining == 0 {
            self.active = None;
            return OutputFault::Pass;
        }
        a.remaining = a.remaining.saturating_sub(1);
        self.active = Some(a);
        self.applied += 1;
        match a.kind {
            FaultKind::Delay => {
                std::thread::sleep(a.delay);
                OutputFault::Pass
            }
            FaultKind::Drop => OutputFault::Drop,
            FaultKind::Corrupt => OutputFault::Corrupt,
            FaultKind::Lie => OutputFault::Lie,
            FaultKind::Clear => OutputFault::Pass,
        }
    }
}

/// Overwrite every 32-bit word of a message with a quiet NaN: non-finite floats, garbage counts
/// and invalid enumeration bytes, all at once.
pub fn corrupt<M: bytemuck::Pod>(m: &mut M) {
    for w in bytemuck::bytes_of_mut(m).chunks_exact_mut(4) {
        w.copy_from_slice(&0x7fc0_0000u32.to_ne_bytes());
    }
}
