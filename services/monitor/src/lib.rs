//! # vigil-monitor
//!
//! The CMP safety monitor process. On every snapshot it takes the trajectory the vehicle is
//! tracking (the latest `ActiveTrajectory`), fixes the ego rollout of the decoder to it and
//! predicts the surrounding vehicles conditioned on it — late fusion, temporally causal: an
//! SV's step τ sees only ego steps before τ (paper eq. 4) — then checks the plan against those
//! predictions and the map, and publishes a `SafetyVerdict`. With `monitor.prediction = "mpp"`
//! it runs the decoder unconditioned instead (the paper's PreType ablation).

pub mod check;

use std::time::Duration;

use thiserror::Error;
use vigil_interfaces::config::{Config, MonitorPrediction};
use vigil_interfaces::ipc::{Ipc, IpcError};
use vigil_interfaces::*;
use vigil_model::{Decoded, LoadError, Model, Workspace};
use vigil_worker::faults::corrupt;
use vigil_worker::{FaultHandler, Heartbeater, OutputFault, Shutdown};

use crate::check::Checker;

/// Errors that stop the monitor.
#[derive(Debug, Error)]
pub enum MonitorError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("loading the model from {path}: {source}")]
    Model { path: String, source: LoadError },
}

/// Run the monitor until `shutdown`.
pub fn run(cfg: &Config, shutdown: &Shutdown) -> Result<(), MonitorError> {
    let model = Model::load(&cfg.model.path).map_err(|source| MonitorError::Model {
        path: cfg.model.path.display().to_string(),
        source,
    })?;
    let mut ws = Workspace::new(&model);
    let mut decoded: Box<Decoded> = boxed_zeroed();
    let mut checker = Checker::new(cfg);
    let ipc = Ipc::new(&cfg.ipc.prefix)?;
    let node = ipc.node("monitor")?;
    let snapshots = ipc.subscriber::<SceneSnapshot>(&node)?;
    let actives = ipc.subscriber::<ActiveTrajectory>(&node)?;
    let verdicts = ipc.publisher::<SafetyVerdict>(&node)?;
    let period = Duration::from_millis(cfg.watchdog.heartbeat_period_ms);
    let mut beat = Heartbeater::new(ipc.publisher(&node)?, WorkerKind::Monitor, period);
    let mut faults = FaultHandler::new(WorkerKind::Monitor, ipc.subscriber(&node)?);
    let mut active: Box<ActiveTrajectory> = boxed_zeroed();
    let mut has_active = false;
    beat.set_state(WorkerState::Running)?;
    tracing::info!(prediction = ?cfg.monitor.prediction, "monitor running");

    while !shutdown.requested() {
        beat.beat.faults_active = faults.active_mask();
        beat.tick()?;
        let Some(snap) = snapshots.receive_timeout(beat.due_in())? else {
            continue;
        };
        let mut header = *snap.user_header();
        header.stamp(Stage::MonitorIn);
        // The trajectory published for the previous tick is the one the vehicle now tracks.
        if let Some(a) = actives.latest()? {
            *active = *a.payload();
            has_active = true;
        }
        let s = snap.payload();
        if s.scene_rejected != 0 {
            continue; // nothing to judge; the supervisor handles the tick without us
        }
        if has_active && active.tick >= header.seq {
            // A trajectory from a later tick than this snapshot (we fell behind): skip it.
            continue;
        }
        let fault = faults.on_output();
        if fault == OutputFault::Drop {
            continue;
        }
        let mut sample = verdicts.loan(&header)?;
        let v = sample.payload_mut();
        v.snapshot_seq = header.seq;
        v.prediction = match cfg.monitor.prediction {
            MonitorPrediction::Cmp => PredictionKind::Cmp,
            MonitorPrediction::Mpp => PredictionKind::Mpp,
        } as u8;
        if !has_active || active.trajectory.num_points < 2 {
            v.status = VerdictStatus::NoTrajectory as u8;
            v.conflict_agent = -1;
            v.min_ttc = vigil_safety::ttc::NEVER;
            v.collision_time = vigil_safety::ttc::NEVER;
        } else {
            v.active_tick = active.tick;
            v.plan_id = active.plan_id;
            checker.rollout(&s.input, &active.trajectory, header.scene_time_ns);
            match cfg.monitor.prediction {
                MonitorPrediction::Cmp => model.decode_cmp(
                    &s.input,
                    &s.features,
                    checker.ego_rollout(),
                    &mut ws,
                    &mut decoded,
                ),
                MonitorPrediction::Mpp => {
                    model.decode_mpp(&s.input, &s.features, &mut ws, &mut decoded)
                }
            }
            checker.check(
                &s.scene,
                &s.input,
                &decoded,
                &active.trajectory,
                header.scene_time_ns,
                v,
            );
        }
        drop(snap);
        if fault == OutputFault::Corrupt {
            corrupt(v);
        }
        sample.user_header_mut().stamp(Stage::MonitorOut);
        verdicts.send(sample)?;
        beat.beat.processed += 1;
    }
    let _ = beat.set_state(WorkerState::Stopping);
    Ok(())
}
