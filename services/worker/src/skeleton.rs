//! The loop every worker process runs, written once: load the model, open the node, the
//! heartbeat and the fault handler, report `Running`, then per turn send a heartbeat when due
//! and let the worker wait for and handle its next input; report `Stopping` at the end.
//!
//! A worker implements [`Worker`]: `start` opens its own ports, `process` is its per-tick path
//! (read top to bottom in one place), `stop` is an optional hook, the way copper's tasks have
//! default hooks around `process`.

use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::prelude::ipc;
use thiserror::Error;
use vigil_interfaces::config::Config;
use vigil_interfaces::ipc::{Ipc, IpcError};
use vigil_interfaces::{WorkerKind, WorkerState};
use vigil_model::{LoadError, Model};

use crate::{FaultHandler, Heartbeater, Shutdown};

/// What stops a worker process.
#[derive(Debug, Error)]
pub enum WorkerError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("loading the model from {path}: {source}")]
    Model { path: String, source: LoadError },
    #[error("real-time placement: {0}")]
    Realtime(#[from] crate::realtime::RealtimeError),
    #[error("installing the standby's promotion handler: {0}")]
    Promotion(std::io::Error),
}

/// Longest a standby waits before it looks at the promotion flag again (a promoted standby
/// takes over within this).
const STANDBY_POLL: Duration = Duration::from_millis(5);

/// What the skeleton owns and lends to the worker on every call.
pub struct Context<'a> {
    pub cfg: &'a Config,
    pub ipc: Ipc,
    pub node: Node<ipc::Service>,
    /// The heartbeat; workers count `beat.beat.processed` / `rejected`.
    pub beat: Heartbeater,
    /// Fault commands addressed to this worker (poll once per output).
    pub faults: FaultHandler,
}

/// A worker process: the encoder, the planner and the monitor.
pub trait Worker: Sized {
    /// Which worker this is (names its node and its heartbeats).
    const KIND: WorkerKind;

    /// Open the worker's ports and build its state; `model` is loaded and checked.
    fn start(cx: &mut Context<'_>, model: Model) -> Result<Self, WorkerError>;

    /// Wait up to `timeout` (the time until the next heartbeat is due) for the next input and
    /// handle it. Returning without work is fine: the loop comes back at once.
    fn process(&mut self, cx: &mut Context<'_>, timeout: Duration) -> Result<(), WorkerError>;

    /// As a warm standby: wait up to `timeout` for the next input and keep only the state a
    /// promoted worker needs at once (the encoder's scene validation, the monitor's tracked
    /// trajectory); run no model and publish nothing.
    fn standby(&mut self, cx: &mut Context<'_>, timeout: Duration) -> Result<(), WorkerError>;

    /// Just promoted: handle what the standby held back (the encoder's scene of this tick).
    fn promoted(&mut self, _cx: &mut Context<'_>) -> Result<(), WorkerError> {
        Ok(())
    }

    /// After the loop, before `Stopping` is reported.
    fn stop(&mut self, _cx: &mut Context<'_>) {}
}

/// Load the model named by `model.path`.
pub fn load_model(cfg: &Config) -> Result<Model, WorkerError> {
    Model::load(&cfg.model.path).map_err(|source| WorkerError::Model {
        path: cfg.model.path.display().to_string(),
        source,
    })
}

/// Run worker `W` until `shutdown`.
pub fn run<W: Worker>(cfg: &Config, shutdown: &Shutdown) -> Result<(), WorkerError> {
    crate::realtime::apply(&cfg.realtime, W::KIND)?;
    let model = load_model(cfg)?;
    let ipc = Ipc::new(&cfg.ipc.prefix)?;
    let node = ipc.node(W::KIND.name())?;
    let period = Duration::from_millis(cfg.watchdog.heartbeat_period_ms);
    let beat = Heartbeater::new(ipc.publisher(&node)?, W::KIND, period);
    #[cfg(feature = "fault-injection")]
    let faults = FaultHandler::new(W::KIND, ipc.subscriber(&node)?);
    #[cfg(not(feature = "fault-injection"))]
    let faults = {
        tracing::info!(
            worker = W::KIND.name(),
            "built without the fault-injection feature: no fault service, fault commands are not obeyed"
        );
        FaultHandler::disabled(W::KIND)
    };
    let mut cx = Context {
        cfg,
        ipc,
        node,
        beat,
        faults,
    };
    let mut worker = W::start(&mut cx, model)?;
    if crate::promotion::is_standby() {
        // Before the first `Standby` beat: the supervisor promotes only a standby that beat.
        crate::promotion::install().map_err(WorkerError::Promotion)?;
        cx.beat.set_state(WorkerState::Standby)?;
        tracing::info!(worker = W::KIND.name(), "standing by");
        while !shutdown.requested() && !crate::promotion::promoted() {
            cx.beat.tick()?;
            cx.faults.discard();
            let timeout = cx.beat.due_in().min(STANDBY_POLL);
            worker.standby(&mut cx, timeout)?;
        }
        if shutdown.requested() {
            let _ = cx.beat.set_state(WorkerState::Stopping);
            return Ok(());
        }
        // A command that came after the last discard was for the worker this one replaces
        // (the campaign's lie that got it killed, say), not for it.
        cx.faults.discard();
        cx.beat.set_state(WorkerState::Running)?;
        tracing::info!(worker = W::KIND.name(), "promoted");
        worker.promoted(&mut cx)?;
    } else {
        cx.beat.set_state(WorkerState::Running)?;
    }
    tracing::info!(worker = W::KIND.name(), "running");
    while !shutdown.requested() {
        cx.beat.beat.faults_active = cx.faults.active_mask();
        cx.beat.tick()?;
        let timeout = cx.beat.due_in();
        worker.process(&mut cx, timeout)?;
    }
    worker.stop(&mut cx);
    let _ = cx.beat.set_state(WorkerState::Stopping);
    Ok(())
}
