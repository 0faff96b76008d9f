//! The scenes the benchmark feeds the stack: a recorded drive of a `val` scenario, replayed.
//!
//! The default scenario is the densest of the suite's "near multiple vehicles" scenarios. When
//! it has fewer surrounding vehicles within the network's radius than asked for (`--agents`),
//! copies of its vehicles shifted by whole lane widths are added, so the network works on the
//! requested count: the latency depends on how many agents are decoded, not on who they are.

use std::path::Path;

use anyhow::{Context, Result};
use vigil_interfaces::*;
use vigil_sim::scenario::{Scenario, ScenarioType};
use vigil_sim::scene::{SceneSource, build, scene_time_ns};
use vigil_sim::suite::Suite;

/// A replayable sequence of scenes.
pub struct Scenes {
    pub name: String,
    pub scenes: Vec<Box<SceneInput>>,
    /// Surrounding agents the network sees in each scene (after padding), min and max.
    pub agents_min: usize,
    pub agents_max: usize,
}

fn in_range(s: &SceneInput) -> usize {
    let e = s.ego_now();
    s.agents()
        .iter()
        .filter(|a| {
            let p = a.history[HISTORY - 1];
            (p.x - e.x).hypot(p.y - e.y) <= SV_RADIUS
        })
        .count()
}

/// Replay scenes of `scn`, from the first tick with a full history to the end.
pub fn replay(scn: &Scenario) -> Vec<Box<SceneInput>> {
    let log = vigil_sim::log::generate(scn);
    let mut out = Vec::new();
    for i in HISTORY - 1..log.ego.len() {
        let frames: Vec<&[vigil_sim::agent::AgentState]> = log.frames[i + 1 - HISTORY..=i]
            .iter()
            .map(|f| f.as_slice())
            .collect();
        let src = SceneSource {
            scenario: scn,
            ego_hist: &log.ego[i + 1 - HISTORY..=i],
            frames: &frames,
            obstacles: &scn.obstacles,
            time_ns: scene_time_ns(i),
        };
        out.push(build(&src));
    }
    out
}

/// Add shifted copies of agents until `want` are within range (as far as capacity allows).
fn pad(s: &mut SceneInput, want: usize) {
    let base = s.num_agents as usize;
    if base == 0 {
        return;
    }
    let mut k = 0;
    while in_range(s) < want && (s.num_agents as usize) < MAX_AGENTS && k < 4 * MAX_AGENTS {
        let src = s.agents[k % base];
        let shift = 3.5 * (1 + k / base) as f32 * if k % 2 == 0 { 1.0 } else { -1.0 };
        let mut a = src;
        a.id = 1_000_000 + k as u32;
        let (sn, cs) = src.history[HISTORY - 1].yaw.sin_cos();
        for h in a.history.iter_mut() {
            // Shift sideways relative to the agent's heading: a neighbour in a parallel lane.
            h.x += -sn * shift;
            h.y += cs * shift;
        }
        let n = s.num_agents as usize;
        s.agents[n] = a;
        s.num_agents += 1;
        k += 1;
    }
}

/// The benchmark's scenes: `scenario` (a suite entry name such as
/// `val/near_multiple_vehicles/003`) or the densest near-multiple-vehicles scenario of `suite`.
pub fn load(
    suites_dir: &Path,
    suite: &str,
    scenario: Option<&str>,
    agents: usize,
) -> Result<Scenes> {
    let suite = Suite::load(suite, suites_dir).with_context(|| format!("loading suite {suite}"))?;
    let mut best: Option<(usize, Scenario, Vec<Box<SceneInput>>)> = None;
    for k in 0..suite.entries.len() {
        let e = &suite.entries[k];
        if scenario.is_none() && e.kind != ScenarioType::NearMultipleVehicles {
            continue;
        }
        let scn = suite
            .scenario(k)
            .with_context(|| format!("generating entry {k}"))?;
        if scenario.is_some_and(|name| scn.name != name) {
            continue;
        }
        let scenes = replay(&scn);
        let density = scenes.iter().map(|s| in_range(s)).sum::<usize>();
        if best.as_ref().is_none_or(|b| density > b.0) {
            best = Some((density, scn, scenes));
        }
        if scenario.is_some() {
            break;
        }
    }
    let (_, scn, mut scenes) = best.with_context(|| match scenario {
        Some(n) => format!("no scenario {n} in the suite"),
        None => "the suite has no near_multiple_vehicles scenario".to_string(),
    })?;
    for s in scenes.iter_mut() {
        pad(s, agents);
    }
    let counts: Vec<usize> = scenes.iter().map(|s| in_range(s).min(MAX_SV)).collect();
    Ok(Scenes {
        name: scn.name.clone(),
        agents_min: counts.iter().copied().min().unwrap_or(0),
        agents_max: counts.iter().copied().max().unwrap_or(0),
        scenes,
    })
}
