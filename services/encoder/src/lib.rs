//! # vigil-encoder
//!
//! The encoder process. Per tick it validates the `SceneInput` (a bad scene is rejected with
//! the field named, counted, and the last good scene is used instead), builds the network's
//! `ModelInput` and runs the scenario backbone — both **directly into a loaned `SceneSnapshot`
//! sample** in shared memory (`loan` → fill in place → `send`), so planner and monitor read the
//! context without any copy.

#![forbid(unsafe_code)]

use std::time::{Duration, Instant};

use vigil_interfaces::ipc::{Publisher, Received, Subscriber};
use vigil_interfaces::*;
use vigil_model::features::{Scratch, build_into};
use vigil_model::{Model, Workspace};
use vigil_worker::faults::corrupt;
use vigil_worker::{Context, OutputFault, Shutdown, Worker, WorkerError};

/// The encoder's state: the model, its ports and the last good scene.
pub struct Encoder {
    model: Model,
    ws: Workspace,
    scenes: Subscriber<SceneInput>,
    snapshots: Publisher<SceneSnapshot>,
    validator: SceneValidator,
    last_good: Box<SceneInput>,
    has_good: bool,
    scratch: Scratch,
    /// As a standby: the last scene received, already validated (with its stamped header and
    /// the verdict), for the first output after a promotion.
    held: Option<(Received<SceneInput>, Header, Result<(), SceneError>)>,
    /// A standby has encoded one scene unpublished (`dry`) to fault its pages in.
    warm: bool,
    dry: bool,
}

impl Worker for Encoder {
    const KIND: WorkerKind = WorkerKind::Encoder;

    fn start(cx: &mut Context<'_>, model: Model) -> Result<Self, WorkerError> {
        // The rules of the model it loaded: a model sees what it was trained on.
        let scratch = Scratch::new(model.features());
        Ok(Self {
            ws: Workspace::new(&model),
            model,
            scenes: cx.ipc.subscriber(&cx.node)?,
            snapshots: cx.ipc.publisher(&cx.node)?,
            validator: match cx.cfg.scheduling.max_clock_lead_ms {
                0 => SceneValidator::new(),
                ms => SceneValidator::with_clock_check(ms as i64 * 1_000_000),
            },
            last_good: boxed_zeroed(),
            has_good: false,
            scratch,
            held: None,
            warm: false,
            dry: false,
        })
    }

    fn process(&mut self, cx: &mut Context<'_>, timeout: Duration) -> Result<(), WorkerError> {
        let Some(scene) = self.scenes.receive_timeout(timeout)? else {
            return Ok(());
        };
        let (header, verdict) = self.validate(&scene);
        self.encode(cx, scene, header, verdict)
    }

    /// Validate every scene (the validator's time and episode state stays current) and keep
    /// the last one good as the fallback, as the worker does; hold the scene for a promotion.
    fn standby(&mut self, cx: &mut Context<'_>, timeout: Duration) -> Result<(), WorkerError> {
        let mut next = self.scenes.receive_timeout(timeout)?;
        // Every queued scene, in order: one left in the queue would be a gap in the time line.
        while let Some(scene) = next {
            self.stand_by_on(cx, scene)?;
            next = self.scenes.try_receive()?;
        }
        Ok(())
    }

    /// The scene this tick's primary died on is encoded now if the supervisor still waits for
    /// its snapshot (it arrived within the snapshot deadline); an older one is left.
    fn promoted(&mut self, cx: &mut Context<'_>) -> Result<(), WorkerError> {
        let Some((scene, header, verdict)) = self.held.take() else {
            return Ok(());
        };
        let age = header
            .at(Stage::EncoderIn)
            .map(|t| vigil_interfaces::time::now_ns().saturating_sub(t));
        if age.is_some_and(|a| a < cx.cfg.deadline.snapshot_ms * 1_000_000) {
            self.encode(cx, scene, header, verdict)?;
        }
        Ok(())
    }
}

impl Encoder {
    /// A standby's handling of one scene: validated (the validator's time and episode state
    /// stays current), kept as the last good one, held for a promotion.
    fn stand_by_on(
        &mut self,
        cx: &mut Context<'_>,
        scene: Received<SceneInput>,
    ) -> Result<(), WorkerError> {
        let (header, verdict) = self.validate(&scene);
        if !self.warm && verdict.is_ok() {
            // The first good scene is encoded unpublished: pages faulted in, the first
            // backbone run not on a deadline.
            self.dry = true;
            let r = self.encode(cx, scene, header, verdict);
            self.dry = false;
            self.warm = true;
            return r;
        }
        if verdict.is_ok() {
            *self.last_good = *scene.payload();
            self.has_good = true;
        }
        self.held = Some((scene, header, verdict));
        Ok(())
    }

    /// Stamp the arrival and validate the scene.
    fn validate(&mut self, scene: &Received<SceneInput>) -> (Header, Result<(), SceneError>) {
        let mut header = *scene.user_header();
        header.stamp(Stage::EncoderIn);
        // Held to the encoder's own stamp of the arrival, not to one the source wrote.
        let verdict =
            self.validator
                .check_at(&header, scene.payload(), header.at(Stage::EncoderIn));
        (header, verdict)
    }

    /// Build and publish the snapshot of a validated scene.
    fn encode(
        &mut self,
        cx: &mut Context<'_>,
        scene: Received<SceneInput>,
        header: Header,
        verdict: Result<(), SceneError>,
    ) -> Result<(), WorkerError> {
        let fault = cx.faults.on_output();
        if fault == OutputFault::Drop {
            return Ok(());
        }
        let mut sample = self.snapshots.loan(&header)?;
        let snap = sample.payload_mut();
        match verdict {
            Ok(()) if fault == OutputFault::Lie && self.has_good => {
                // The lie (fault injection): the last good scene again under this tick's
                // header, as an encoder replaying an old snapshot would send it.
                snap.scene = *self.last_good;
            }
            Ok(()) => {
                snap.scene = *scene.payload();
                *self.last_good = *scene.payload();
                self.has_good = true;
            }
            Err(e) => {
                let rejected = &mut cx.beat.beat.rejected;
                *rejected += 1;
                // Every rejection is counted; the log is kept readable under a flood.
                if *rejected <= 10 || (*rejected).is_multiple_of(100) {
                    tracing::warn!(
                        tick = header.seq,
                        rejected = *rejected,
                        "scene rejected: {e}"
                    );
                }
                snap.scene = *self.last_good;
                snap.scene_rejected = 1;
            }
        }
        drop(scene);
        if self.has_good {
            build_into(&snap.scene, &mut snap.input, &mut self.scratch);
            let t = Instant::now();
            self.model
                .backbone(&snap.input, &mut self.ws, &mut snap.features);
            snap.backbone_us = t.elapsed().as_micros().min(u32::MAX as u128) as u32;
        }
        if fault == OutputFault::Corrupt {
            corrupt(snap);
        }
        if self.dry {
            return Ok(()); // a standby's warm-up: the loan goes back unsent
        }
        sample.user_header_mut().stamp(Stage::EncoderOut);
        self.snapshots.send(sample)?;
        cx.beat.beat.processed += 1;
        Ok(())
    }
}

/// Run the encoder until `shutdown`.
pub fn run(cfg: &vigil_interfaces::config::Config, shutdown: &Shutdown) -> Result<(), WorkerError> {
    vigil_worker::run::<Encoder>(cfg, shutdown)
}
