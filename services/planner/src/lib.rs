//! # vigil-planner
//!
//! The MPP planner process. On each `PlanRequest` it takes the snapshot the request names
//! (read in place from shared memory), runs the interactive autoregressive decoder for the ego
//! and the surrounding vehicles jointly (K modes), and selects the ego mode by confidence
//! penalised for time to collision, `p̂_k = p_k − α·𝟙(min_i τ_ik < τ0)` (paper §3.3), where
//! τ_ik is the time to collision of ego mode k against the most confident prediction of agent i.

pub mod select;

use std::time::{Duration, Instant};

use thiserror::Error;
use vigil_interfaces::config::Config;
use vigil_interfaces::ipc::{Ipc, IpcError, Received};
use vigil_interfaces::*;
use vigil_model::{Decoded, LoadError, Model, Workspace};
use vigil_worker::faults::corrupt;
use vigil_worker::{FaultHandler, Heartbeater, OutputFault, Shutdown};

use crate::select::Selector;

/// Errors that stop the planner.
#[derive(Debug, Error)]
pub enum PlannerError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("loading the model from {path}: {source}")]
    Model { path: String, source: LoadError },
}

/// Run the planner until `shutdown`.
pub fn run(cfg: &Config, shutdown: &Shutdown) -> Result<(), PlannerError> {
    let model = Model::load(&cfg.model.path).map_err(|source| PlannerError::Model {
        path: cfg.model.path.display().to_string(),
        source,
    })?;
    let mut ws = Workspace::new(&model);
    let mut decoded: Box<Decoded> = boxed_zeroed();
    let mut selector = Selector::new(cfg);
    let ipc = Ipc::new(&cfg.ipc.prefix)?;
    let node = ipc.node("planner")?;
    let requests = ipc.subscriber::<PlanRequest>(&node)?;
    let snapshots = ipc.subscriber::<SceneSnapshot>(&node)?;
    let plans = ipc.publisher::<Plan>(&node)?;
    let period = Duration::from_millis(cfg.watchdog.heartbeat_period_ms);
    let mut beat = Heartbeater::new(ipc.publisher(&node)?, WorkerKind::Planner, period);
    let mut faults = FaultHandler::new(WorkerKind::Planner, ipc.subscriber(&node)?);
    let mut held: Option<Received<SceneSnapshot>> = None;
    let mut next_plan_id: u64 = 1;
    beat.set_state(WorkerState::Running)?;
    tracing::info!("planner running");

    while !shutdown.requested() {
        beat.beat.faults_active = faults.active_mask();
        beat.tick()?;
        // Keep only the newest snapshot borrowed.
        if let Some(s) = snapshots.latest()? {
            held = Some(s);
        }
        let Some(req) = requests.receive_timeout(beat.due_in())? else {
            continue;
        };
        let mut header = *req.user_header();
        header.stamp(Stage::PlannerIn);
        let request = *req.payload();
        drop(req);
        // The snapshot may still be on its way; wait for it up to the plan deadline.
        let deadline = Instant::now() + Duration::from_millis(cfg.deadline.plan_ms);
        while held
            .as_ref()
            .is_none_or(|s| s.user_header().seq < request.snapshot_seq)
        {
            match snapshots.receive_until(deadline)? {
                Some(s) => held = Some(s),
                None => break,
            }
        }
        let fault = faults.on_output();
        if fault == OutputFault::Drop {
            continue;
        }
        let mut sample = plans.loan(&header)?;
        let plan = sample.payload_mut();
        plan.plan_id = next_plan_id;
        next_plan_id += 1;
        plan.request_id = request.request_id;
        plan.snapshot_seq = request.snapshot_seq;
        plan.reason = request.reason;
        match held
            .as_ref()
            .filter(|s| s.user_header().seq == request.snapshot_seq)
        {
            Some(snap) => {
                let snap = snap.payload();
                model.decode_mpp(&snap.input, &snap.features, &mut ws, &mut decoded);
                selector.select(
                    &snap.scene,
                    &snap.input,
                    &decoded,
                    header.scene_time_ns,
                    plan,
                );
                plan.status = PlanStatus::Ok as u8;
            }
            None => {
                plan.status = PlanStatus::StaleSnapshot as u8;
                beat.beat.rejected += 1;
                tracing::warn!(
                    want = request.snapshot_seq,
                    have = held.as_ref().map(|s| s.user_header().seq),
                    "no snapshot for the request"
                );
            }
        }
        if fault == OutputFault::Corrupt {
            corrupt(plan);
        }
        sample.user_header_mut().stamp(Stage::PlannerOut);
        plans.send(sample)?;
        beat.beat.processed += 1;
    }
    let _ = beat.set_state(WorkerState::Stopping);
    Ok(())
}
