//! # vigil-monitor
//!
//! The CMP safety monitor process. On every snapshot it takes the trajectory the vehicle is
//! tracking (the latest `ActiveTrajectory`), fixes the ego rollout of the decoder to it and
//! predicts the surrounding vehicles conditioned on it — late fusion, temporally causal: an
//! SV's step τ sees only ego steps before τ (paper eq. 4) — then checks the plan against those
//! predictions and the map, and publishes a `SafetyVerdict`. With `monitor.prediction = "mpp"`
//! it runs the decoder unconditioned instead (the paper's PreType ablation).

#![forbid(unsafe_code)]

pub mod check;

use std::time::Duration;

use vigil_interfaces::config::MonitorPrediction;
use vigil_interfaces::ipc::{Publisher, Subscriber};
use vigil_interfaces::*;
use vigil_model::{Decoded, Model, Workspace};
use vigil_worker::faults::corrupt;
use vigil_worker::{Context, OutputFault, Shutdown, Worker, WorkerError};

use crate::check::Checker;

/// The monitor's state: the model, its ports and the trajectory the vehicle tracks.
pub struct Monitor {
    model: Model,
    ws: Workspace,
    decoded: Box<Decoded>,
    checker: Checker,
    /// CMP decodes this many chunks (`Model::monitor_decode_chunks` of the checked horizon).
    cmp_chunks: usize,
    prediction: MonitorPrediction,
    snapshots: Subscriber<SceneSnapshot>,
    actives: Subscriber<ActiveTrajectory>,
    verdicts: Publisher<SafetyVerdict>,
    active: Box<ActiveTrajectory>,
    has_active: bool,
    /// Episode of the last snapshot: at a change, the trajectory tracked so far belongs to the
    /// previous episode and is not judged against the new one's scene.
    episode: Option<u32>,
    /// A standby has judged one snapshot unpublished (`dry`) to fault its pages in.
    warm: bool,
    dry: bool,
}

impl Worker for Monitor {
    const KIND: WorkerKind = WorkerKind::Monitor;

    fn start(cx: &mut Context<'_>, model: Model) -> Result<Self, WorkerError> {
        let checker = Checker::new(cx.cfg);
        let cmp_chunks = model.monitor_decode_chunks(checker.chunks());
        tracing::info!(prediction = ?cx.cfg.monitor.prediction, cmp_chunks, "monitor prediction");
        Ok(Self {
            cmp_chunks,
            ws: Workspace::new(&model),
            model,
            decoded: boxed_zeroed(),
            checker,
            prediction: cx.cfg.monitor.prediction,
            snapshots: cx.ipc.subscriber(&cx.node)?,
            actives: cx.ipc.subscriber(&cx.node)?,
            verdicts: cx.ipc.publisher(&cx.node)?,
            active: boxed_zeroed(),
            has_active: false,
            episode: None,
            warm: false,
            dry: false,
        })
    }

    fn process(&mut self, cx: &mut Context<'_>, timeout: Duration) -> Result<(), WorkerError> {
        let Some(snap) = self.snapshots.receive_timeout(timeout)? else {
            return Ok(());
        };
        self.judge(cx, snap)
    }

    /// Follow the episodes and the tracked trajectory; judge the first snapshot without
    /// publishing (its pages faulted in, its first decode not on a deadline).
    fn standby(&mut self, cx: &mut Context<'_>, timeout: Duration) -> Result<(), WorkerError> {
        if let Some(snap) = self.snapshots.receive_timeout(timeout)? {
            if self.warm {
                let episode = snap.payload().scene.episode;
                drop(snap);
                self.track(episode)?;
            } else {
                self.dry = true;
                let r = self.judge(cx, snap);
                self.dry = false;
                self.warm = true;
                r?;
            }
        }
        Ok(())
    }
}

impl Monitor {
    /// Judge the tracked trajectory on `snap` and publish the verdict.
    fn judge(
        &mut self,
        cx: &mut Context<'_>,
        snap: vigil_interfaces::ipc::Received<SceneSnapshot>,
    ) -> Result<(), WorkerError> {
        let mut header = *snap.user_header();
        header.stamp(Stage::MonitorIn);
        let s = snap.payload();
        self.track(s.scene.episode)?;
        if s.scene_rejected != 0 {
            return Ok(()); // nothing to judge; the supervisor handles the tick without us
        }
        if self.has_active && self.active.tick >= header.seq {
            // A trajectory from a later tick than this snapshot (we fell behind): skip it.
            return Ok(());
        }
        let fault = cx.faults.on_output();
        if fault == OutputFault::Drop {
            return Ok(());
        }
        let mut sample = self.verdicts.loan(&header)?;
        let v = sample.payload_mut();
        v.snapshot_seq = header.seq;
        v.prediction = match self.prediction {
            MonitorPrediction::Cmp => PredictionKind::Cmp,
            MonitorPrediction::Mpp => PredictionKind::Mpp,
        } as u8;
        let active = &self.active;
        if !self.has_active || active.trajectory.num_points < 2 {
            v.status = VerdictStatus::NoTrajectory as u8;
            v.conflict_agent = -1;
            v.min_ttc = vigil_safety::ttc::NEVER;
            v.collision_time = vigil_safety::ttc::NEVER;
        } else {
            v.active_tick = active.tick;
            v.plan_id = active.plan_id;
            self.checker
                .rollout(&s.input, &active.trajectory, header.scene_time_ns);
            match self.prediction {
                MonitorPrediction::Cmp => self.model.decode_cmp_chunks(
                    &s.input,
                    &s.features,
                    self.checker.ego_rollout(),
                    self.cmp_chunks,
                    &mut self.ws,
                    &mut self.decoded,
                ),
                MonitorPrediction::Mpp => {
                    self.model
                        .decode_mpp(&s.input, &s.features, &mut self.ws, &mut self.decoded)
                }
            }
            self.checker.check(
                &s.scene,
                &s.input,
                &self.decoded,
                &active.trajectory,
                header.scene_time_ns,
                v,
            );
        }
        v.probe_agent = self.checker.probe(&s.scene, &s.input, &self.decoded);
        drop(snap);
        match fault {
            OutputFault::Corrupt => corrupt(v),
            // Stuck at "all clear" (fault injection only): whatever it found — the probe's
            // conflict too — nothing to report.
            OutputFault::Lie => {
                v.status = VerdictStatus::Safe as u8;
                v.flags = 0;
                v.conflict_agent = -1;
                v.probe_agent = -1;
                v.min_ttc = 1e9;
                v.collision_time = 1e9;
            }
            _ => {}
        }
        if self.dry {
            return Ok(()); // a standby's warm-up: the loan goes back unsent
        }
        sample.user_header_mut().stamp(Stage::MonitorOut);
        self.verdicts.send(sample)?;
        cx.beat.beat.processed += 1;
        Ok(())
    }

    /// Follow the trajectory the vehicle tracks: the one published for the previous tick —
    /// unless this snapshot starts a new episode: every trajectory published so far was
    /// published before its first scene, so belongs to the last one (judging it here made the
    /// first verdict of an episode depend on which episode ran before).
    fn track(&mut self, episode: u32) -> Result<(), WorkerError> {
        let latest = self.actives.latest()?;
        if self.episode != Some(episode) {
            self.episode = Some(episode);
            self.has_active = false;
        } else if let Some(a) = latest {
            *self.active = *a.payload();
            self.has_active = true;
        }
        Ok(())
    }
}

/// Run the monitor until `shutdown`.
pub fn run(cfg: &vigil_interfaces::config::Config, shutdown: &Shutdown) -> Result<(), WorkerError> {
    vigil_worker::run::<Monitor>(cfg, shutdown)
}
