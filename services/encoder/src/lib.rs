//! # vigil-encoder
//!
//! The encoder process. Per tick it validates the `SceneInput` (a bad scene is rejected with
//! the field named, counted, and the last good scene is used instead), builds the network's
//! `ModelInput` and runs the scenario backbone — both **directly into a loaned `SceneSnapshot`
//! sample** in shared memory (`loan` → fill in place → `send`), so planner and monitor read the
//! context without any copy.

use std::time::Instant;

use thiserror::Error;
use vigil_interfaces::config::Config;
use vigil_interfaces::ipc::{Ipc, IpcError};
use vigil_interfaces::*;
use vigil_model::features::{Scratch, build_into};
use vigil_model::{LoadError, Model, Workspace};
use vigil_worker::faults::corrupt;
use vigil_worker::{FaultHandler, Heartbeater, OutputFault, Shutdown};

/// Errors that stop the encoder.
#[derive(Debug, Error)]
pub enum EncoderError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("loading the model from {path}: {source}")]
    Model { path: String, source: LoadError },
}

/// Run the encoder until `shutdown`.
pub fn run(cfg: &Config, shutdown: &Shutdown) -> Result<(), EncoderError> {
    let model = Model::load(&cfg.model.path).map_err(|source| EncoderError::Model {
        path: cfg.model.path.display().to_string(),
        source,
    })?;
    let mut ws = Workspace::new(&model);
    let ipc = Ipc::new(&cfg.ipc.prefix)?;
    let node = ipc.node("encoder")?;
    let scenes = ipc.subscriber::<SceneInput>(&node)?;
    let snapshots = ipc.publisher::<SceneSnapshot>(&node)?;
    let period = std::time::Duration::from_millis(cfg.watchdog.heartbeat_period_ms);
    let mut beat = Heartbeater::new(ipc.publisher(&node)?, WorkerKind::Encoder, period);
    let mut faults = FaultHandler::new(WorkerKind::Encoder, ipc.subscriber(&node)?);

    let mut validator = SceneValidator::new();
    let mut last_good: Box<SceneInput> = boxed_zeroed();
    let mut has_good = false;
    let mut scratch = Scratch::default();
    beat.set_state(WorkerState::Running)?;
    tracing::info!("encoder running");

    while !shutdown.requested() {
        beat.beat.faults_active = faults.active_mask();
        beat.tick()?;
        let Some(scene) = scenes.receive_timeout(beat.due_in())? else {
            continue;
        };
        let mut header = *scene.user_header();
        header.stamp(Stage::EncoderIn);
        let verdict = validator.check(&header, scene.payload());
        let fault = faults.on_output();
        if fault == OutputFault::Drop {
            continue;
        }
        let mut sample = snapshots.loan(&header)?;
        let snap = sample.payload_mut();
        match verdict {
            Ok(()) => {
                snap.scene = *scene.payload();
                *last_good = *scene.payload();
                has_good = true;
            }
            Err(e) => {
                beat.beat.rejected += 1;
                // Every rejection is counted; the log is kept readable under a flood.
                if beat.beat.rejected <= 10 || beat.beat.rejected % 100 == 0 {
                    tracing::warn!(
                        tick = header.seq,
                        rejected = beat.beat.rejected,
                        "scene rejected: {e}"
                    );
                }
                snap.scene = *last_good;
                snap.scene_rejected = 1;
            }
        }
        drop(scene);
        if has_good {
            build_into(&snap.scene, &mut snap.input, &mut scratch);
            let t = Instant::now();
            model.backbone(&snap.input, &mut ws, &mut snap.features);
            snap.backbone_us = t.elapsed().as_micros().min(u32::MAX as u128) as u32;
        }
        if fault == OutputFault::Corrupt {
            corrupt(snap);
        }
        sample.user_header_mut().stamp(Stage::EncoderOut);
        snapshots.send(sample)?;
        beat.beat.processed += 1;
    }
    let _ = beat.set_state(WorkerState::Stopping);
    Ok(())
}
