//! The network's own cost on this machine, measured beside the stack's latencies so that the
//! bench's figures can be read as ratios on any computer: thread CPU time of the encoder's
//! backbone, the monitor's CMP (the chunks it decodes for its checked horizon) and the
//! planner's MPP and its candidate selection (the rest of a plan's work) on the bench's own
//! scenes, and the machine's single-thread GEMM peak.

use anyhow::{Context, Result};
use serde::Serialize;
use vigil_interfaces::config::{Config, PlannerSelection};
use vigil_interfaces::time::thread_cpu_ns;
use vigil_interfaces::*;
use vigil_model::features::{Scratch, build_into};
use vigil_model::{Decoded, Model, Workspace, linalg};

use crate::hist::{Latency, Percentiles};

/// CPU time per pass (ms) and the GEMM peak (GFLOP/s).
#[derive(Debug, Serialize, Default, Clone)]
pub struct ModelCpu {
    pub backbone: Percentiles,
    pub cmp: Percentiles,
    pub mpp: Percentiles,
    /// The planner's selection among candidates after MPP (`planner.selection`).
    pub selection: Percentiles,
    /// Chunks of 0.5 s the monitor's CMP decodes.
    pub cmp_chunks: usize,
    pub gemm_peak_gflops: f64,
}

/// Measure the three passes on `scenes` (each in turn, `runs` passes in all), on this thread.
pub fn measure(cfg: &Config, scenes: &[Box<SceneInput>], runs: usize) -> Result<ModelCpu> {
    let model = Model::load(&cfg.model.path)
        .with_context(|| format!("loading the model at {}", cfg.model.path.display()))?;
    let chunks = model.monitor_decode_chunks(vigil_monitor::check::Checker::new(cfg).chunks());
    let mut ws = Workspace::new(&model);
    let mut scratch = Scratch::new(model.features());
    let mut input: Box<ModelInput> = boxed_zeroed();
    let mut feats = Box::new([0.0f32; SNAPSHOT_FEATURES]);
    let mut out = Decoded::boxed();
    // The monitor's rollout is the plan in the ego frame; its values do not change the work.
    let mut rollout = [[0.0f32; 2]; HORIZON];
    for (t, r) in rollout.iter_mut().enumerate() {
        *r = [(t + 1) as f32 * 1.2, 0.0];
    }
    let (mut bb, mut cmp, mut mpp, mut sel) = (
        Latency::default(),
        Latency::default(),
        Latency::default(),
        Latency::default(),
    );
    let mut plan: Box<Plan> = boxed_zeroed();
    let mut guarded = vigil_planner::guarded::Guarded::new(cfg);
    let mut paper = vigil_planner::select::Selector::new(cfg);
    let timed = |l: &mut Latency, warm: bool, f: &mut dyn FnMut()| {
        let c = thread_cpu_ns();
        f();
        if !warm {
            l.record_ns(thread_cpu_ns() - c);
        }
    };
    for k in 0..runs + 5 {
        let warm = k < 5;
        let scene = &scenes[k % scenes.len()];
        let t0 = scene.history_time_ns[HISTORY - 1];
        build_into(scene, &mut input, &mut scratch);
        timed(&mut bb, warm, &mut || {
            model.backbone(&input, &mut ws, &mut feats)
        });
        timed(&mut cmp, warm, &mut || {
            model.decode_cmp_chunks(&input, &feats, &rollout, chunks, &mut ws, &mut out)
        });
        timed(&mut mpp, warm, &mut || {
            model.decode_mpp(&input, &feats, &mut ws, &mut out)
        });
        timed(&mut sel, warm, &mut || match cfg.planner.selection {
            PlannerSelection::Guarded => guarded.select(scene, &input, &out, None, t0, &mut plan),
            PlannerSelection::Paper => paper.select(scene, &input, &out, t0, &mut plan),
        });
    }
    Ok(ModelCpu {
        backbone: bb.percentiles(),
        cmp: cmp.percentiles(),
        mpp: mpp.percentiles(),
        selection: sel.percentiles(),
        cmp_chunks: chunks,
        gemm_peak_gflops: linalg::gemm_peak_gflops(),
    })
}
