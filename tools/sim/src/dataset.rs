//! Training samples from expert logs: windows of 2 s history and 8 s future at 10 Hz, turned
//! into the network's `ModelInput` by `vigil_model::features` (the same code the encoder runs,
//! so training and serving see identical inputs) and written as safetensors shards by
//! `vigil_model::dataset::ShardWriter`.
//!
//! For each window at log index `i` the `SceneInput` is built from the log (the ego's history
//! is the expert's), featurised, and the future of every model slot (`ModelInput::agent_id`,
//! the ego in slot 0) is looked up in the log for the next 80 steps, relative to
//! `ModelInput::origin`; steps where the agent has left or the log has ended are invalid.

use vigil_interfaces::*;
use vigil_model::dataset::{Meta, Target};
use vigil_model::features;

use crate::log::Log;
use crate::scenario::{Scenario, WARMUP_TICKS};
use crate::scene::{SceneSource, build_into, scene_time_ns};

/// One training sample.
pub struct Sample {
    pub input: Box<ModelInput>,
    pub target: Box<Target>,
    pub meta: Meta,
}

/// Log indices of the windows of a log: from the scenario start, every `stride` ticks, while a
/// full future fits.
pub fn windows(log: &Log, stride: usize) -> Vec<usize> {
    windows_for(log.len(), stride)
}

/// [`windows`] of a log of `len` indices.
pub fn windows_for(len: usize, stride: usize) -> Vec<usize> {
    let last = len.saturating_sub(1 + HORIZON);
    (WARMUP_TICKS..=last).step_by(stride.max(1)).collect()
}

/// The future of every slot of `input`, from the log, starting after index `i`.
pub fn target(log: &Log, input: &ModelInput, i: usize) -> Box<Target> {
    target_with(
        input,
        |h| log.ego.get(i + h).map(|e| (e.x, e.y)),
        |id, h| {
            log.track(id)
                .and_then(|tr| tr.at(i + h))
                .map(|a| (a.x, a.y))
        },
    )
}

/// The future of every slot of `input`: `ego(h)` and `agent(id, h)` give the position `h`
/// steps after now (1..=HORIZON), `None` where there is none.
pub fn target_with(
    input: &ModelInput,
    ego: impl Fn(usize) -> Option<(f64, f64)>,
    agent: impl Fn(u32, usize) -> Option<(f64, f64)>,
) -> Box<Target> {
    let mut t: Box<Target> = boxed_zeroed();
    let o = input.origin;
    for slot in 0..MODEL_AGENTS {
        if input.agent_mask[slot] == 0.0 {
            continue;
        }
        let id = input.agent_id[slot];
        for h in 1..=HORIZON {
            let pos = if slot == 0 { ego(h) } else { agent(id, h) };
            if let Some((x, y)) = pos {
                t.fut_xy[slot][h - 1] = [x as f32 - o[0], y as f32 - o[1]];
                t.fut_valid[slot][h - 1] = 1.0;
            }
        }
    }
    t
}

/// The scene at log index `i`, from the log.
pub fn scene_at(scn: &Scenario, log: &Log, i: usize, out: &mut SceneInput) {
    let start = (i + 1).saturating_sub(HISTORY);
    let refs: Vec<&[crate::agent::AgentState]> =
        log.frames[start..=i].iter().map(|f| f.as_slice()).collect();
    let src = SceneSource {
        scenario: scn,
        ego_hist: &log.ego[start..=i],
        frames: &refs,
        obstacles: &scn.obstacles,
        time_ns: scene_time_ns(i),
    };
    build_into(&src, out);
}

/// Every sample of one scenario's log, featurised with `rules`.
pub fn samples(scn: &Scenario, log: &Log, stride: usize, rules: features::Rules) -> Vec<Sample> {
    let mut scene: Box<SceneInput> = boxed_zeroed();
    let mut scratch = features::Scratch::new(rules);
    windows(log, stride)
        .into_iter()
        .map(|i| {
            scene_at(scn, log, i, &mut scene);
            let mut input: Box<ModelInput> = boxed_zeroed();
            features::build_into(&scene, &mut input, &mut scratch);
            let target = target(log, &input, i);
            let meta = Meta {
                seed: scn.seed,
                scenario_type: scn.kind.index() as u32,
                tick: (i - WARMUP_TICKS) as u32,
                source: Meta::EXPERT,
            };
            Sample {
                input,
                target,
                meta,
            }
        })
        .collect()
}

/// Windows per log of a scenario of `ticks` ticks.
pub fn windows_count(ticks: usize, stride: usize) -> usize {
    let len = WARMUP_TICKS + ticks + 1;
    let last = len.saturating_sub(1 + HORIZON);
    if last < WARMUP_TICKS {
        0
    } else {
        (last - WARMUP_TICKS) / stride.max(1) + 1
    }
}

/// Written beside the shards.
pub const FORMAT_README: &str = "# vigil training shards\n\
\n\
Written by `vigil dataset` from expert logs of the simulator's training seeds (never the `val`\n\
suite's). Each `shard_NNNNN.safetensors` holds B samples; every tensor has a leading sample\n\
dimension. One tensor per `vigil_interfaces::ModelInput` field (named after the field:\n\
`agent_xy` [B,33,21,2] f32, `agent_valid` [B,33,21], `agent_attr` [B,33,5], `agent_mask` [B,33],\n\
`lane_xy` [B,256,2], `lane_attr` [B,256,8], `route_xy` [B,64,2], `obs_xy` [B,16,2], index arrays\n\
i32 with -1 for none, ...), plus `fut_xy` [B,33,80,2] f32 (future positions relative to\n\
`origin`, steps 1..80 after now), `fut_valid` [B,33,80] (1 where the agent exists) and `meta`\n\
[B,4] u32 (scenario seed, scenario type index, tick, reserved). Slot 0 is the ego (the expert's\n\
drive); positions are relative to the ego's current position, scene orientation. The field table\n\
is `vigil_model::dataset::INPUT_FIELDS` / `TARGET_FIELDS`.\n";
