//! The scenes the benchmark feeds the stack: a `val` scenario driven closed loop (the ego
//! follows the stack's published trajectory on the simulator's tracker, the other vehicles
//! replay their log), or with `--open-loop` the expert's recorded drive replayed whatever the
//! stack answers. Replayed, the vehicle never follows the stack, so its plans drift from the
//! ego and deviation replans inflate the replan share; closed loop, the stack plans for the
//! vehicle it drives, as on a car.
//!
//! The default scenario is the densest of the suite's "near multiple vehicles" scenarios. When
//! it has fewer surrounding vehicles within the network's radius than asked for (`--agents`),
//! copies of its vehicles shifted by whole lane widths are added, so the network works on the
//! requested count: the latency depends on how many agents are decoded, not on who they are.

use std::path::Path;

use anyhow::{Context, Result};
use vigil_interfaces::time::ns_to_secs;
use vigil_interfaces::*;
use vigil_sim::agent::{EgoShape, EgoState};
use vigil_sim::log::Log;
use vigil_sim::scenario::{DT, Scenario, ScenarioType, WARMUP_TICKS};
use vigil_sim::scene::{SceneSource, build, scene_time_ns};
use vigil_sim::suite::Suite;
use vigil_sim::tracker::{Tracker, from_trajectory};

/// A replayable sequence of scenes.
pub struct Scenes {
    pub name: String,
    /// The expert's drive replayed (padded): the open-loop source, and the scenes the
    /// network's own cost is timed on.
    pub scenes: Vec<Box<SceneInput>>,
    /// The scenario itself and its log, for the closed loop.
    pub scenario: Scenario,
    pub log: Log,
    /// Requested surrounding vehicles (`--agents`).
    pub want: usize,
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

/// The scene of tick `i`: the ego's states `ego[..=i]`, the log's frames up to `i`.
fn scene_at(scn: &Scenario, log: &Log, ego: &[EgoState], i: usize) -> Box<SceneInput> {
    let start = (i + 1).saturating_sub(HISTORY);
    let frames: Vec<&[vigil_sim::agent::AgentState]> =
        log.frames[start..=i].iter().map(|f| f.as_slice()).collect();
    build(&SceneSource {
        scenario: scn,
        ego_hist: &ego[start..=i],
        frames: &frames,
        obstacles: &scn.obstacles,
        time_ns: scene_time_ns(i),
    })
}

/// Replay scenes of `scn`'s `log`, from the first tick with a full history to the end.
pub fn replay(scn: &Scenario, log: &Log) -> Vec<Box<SceneInput>> {
    (HISTORY - 1..log.ego.len())
        .map(|i| scene_at(scn, log, &log.ego, i))
        .collect()
}

/// Whether `a` is in the ego's corridor now (its lane, from 15 m behind to 100 m ahead), or
/// within 10 m of it: a copy put there would be a collision the log never had, and the
/// benchmark would measure danger stops instead of the stack's ordinary work.
fn in_ego_corridor(s: &SceneInput, a: &Agent) -> bool {
    let e = s.ego_now();
    let p = a.history[HISTORY - 1];
    let (sn, cs) = e.yaw.sin_cos();
    let (dx, dy) = (p.x - e.x, p.y - e.y);
    let (lon, lat) = (cs * dx + sn * dy, -sn * dx + cs * dy);
    let half = 0.5 * (s.ego.width + a.width) + 0.8;
    dx.hypot(dy) < 10.0 || (lat.abs() < half && (-15.0..100.0).contains(&lon))
}

/// Add shifted copies of agents until `want` are within range (as far as capacity allows),
/// none in the ego's corridor.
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
        k += 1;
        if in_ego_corridor(s, &a) {
            continue;
        }
        let n = s.num_agents as usize;
        s.agents[n] = a;
        s.num_agents += 1;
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
    let mut best: Option<(usize, Scenario, Log, Vec<Box<SceneInput>>)> = None;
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
        let log = vigil_sim::log::generate(&scn);
        let scenes = replay(&scn, &log);
        let density = scenes.iter().map(|s| in_range(s)).sum::<usize>();
        if best.as_ref().is_none_or(|b| density > b.0) {
            best = Some((density, scn, log, scenes));
        }
        if scenario.is_some() {
            break;
        }
    }
    let (_, scn, log, mut scenes) = best.with_context(|| match scenario {
        Some(n) => format!("no scenario {n} in the suite"),
        None => "the suite has no near_multiple_vehicles scenario".to_string(),
    })?;
    for s in scenes.iter_mut() {
        pad(s, agents);
    }
    let counts: Vec<usize> = scenes.iter().map(|s| in_range(s).min(MAX_SV)).collect();
    Ok(Scenes {
        name: scn.name.clone(),
        scenario: scn,
        log,
        want: agents,
        agents_min: counts.iter().copied().min().unwrap_or(0),
        agents_max: counts.iter().copied().max().unwrap_or(0),
        scenes,
    })
}

/// The closed loop: the ego moved along the stack's trajectory by the simulator's tracker, the
/// other vehicles on their log; at the scenario's end the drive starts again (a new episode).
pub struct ClosedLoop<'a> {
    scn: &'a Scenario,
    log: &'a Log,
    tracker: Tracker,
    want: usize,
    ego: Vec<EgoState>,
    /// Ticks driven in this lap.
    k: usize,
    pub lap: u32,
}

impl<'a> ClosedLoop<'a> {
    pub fn new(s: &'a Scenes) -> Self {
        let scn = &s.scenario;
        Self {
            scn,
            log: &s.log,
            tracker: Tracker::new(EgoShape {
                length: scn.ego.length,
                width: scn.ego.width,
                wheelbase: scn.ego.wheelbase,
            }),
            want: s.want,
            ego: s.log.ego[..=WARMUP_TICKS].to_vec(),
            k: 0,
            lap: 0,
        }
    }

    /// The scene of the current tick, padded to the requested vehicles.
    pub fn scene(&self) -> Box<SceneInput> {
        let mut scene = scene_at(self.scn, self.log, &self.ego, WARMUP_TICKS + self.k);
        pad(&mut scene, self.want);
        scene.episode = self.lap;
        scene
    }

    /// Move the ego one tick along `active` (the last trajectory the stack published; without
    /// one, the log's ego, as before the stack's first answer), or start the next lap at the
    /// scenario's end.
    pub fn advance(&mut self, active: Option<&Trajectory>) {
        let i = WARMUP_TICKS + self.k;
        let pts = active.map(from_trajectory).unwrap_or_default();
        let next = match active {
            Some(a) if !pts.is_empty() => {
                let t_rel = ns_to_secs(scene_time_ns(i) - a.t0_ns);
                self.tracker.step(&self.ego[i], &pts, t_rel, DT)
            }
            _ => self.log.ego[i + 1],
        };
        self.ego.push(next);
        self.k += 1;
        if self.k >= self.scn.ticks {
            self.ego.truncate(WARMUP_TICKS + 1);
            self.ego.copy_from_slice(&self.log.ego[..=WARMUP_TICKS]);
            self.k = 0;
            self.lap += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vigil_sim::tracker::{PlanPoint, to_trajectory};

    fn scenes(agents: usize) -> Scenes {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/suites");
        load(&dir, "val", None, agents).unwrap()
    }

    /// A stop where the ego stands: every point at its position, speed 0.
    fn hold(e: &AgentState, t0_ns: i64) -> Trajectory {
        let pts: Vec<PlanPoint> = (0..TRAJ_POINTS)
            .map(|k| PlanPoint {
                t: k as f64 * DT,
                x: e.x as f64,
                y: e.y as f64,
                yaw: e.yaw as f64,
                v: 0.0,
                a: 0.0,
                kappa: 0.0,
            })
            .collect();
        to_trajectory(&pts, t0_ns)
    }

    #[test]
    fn the_closed_loop_ego_follows_the_stacks_trajectory_not_the_log() {
        let s = scenes(0);
        let mut cl = ClosedLoop::new(&s);
        let first = cl.scene();
        let start = *first.ego_now();
        let mut last = start;
        for _ in 0..30 {
            let scene = cl.scene();
            last = *scene.ego_now();
            let t0 = scene.history_time_ns[HISTORY - 1];
            cl.advance(Some(&hold(&last, t0)));
        }
        let moved = (last.x - start.x).hypot(last.y - start.y);
        let speed = last.vx.hypot(last.vy);
        // The log's ego drives on (the scenario's expert moves in 3 s); told to stop, it stops.
        let log_end = s.scenes[30].ego_now();
        let log_moved = (log_end.x - start.x).hypot(log_end.y - start.y);
        assert!(log_moved > 5.0, "the log's ego moved only {log_moved} m");
        assert!(
            moved < 0.5 * log_moved && speed < 1.0,
            "told to hold, the ego moved {moved} m (log {log_moved} m) and goes {speed} m/s"
        );
    }

    #[test]
    fn without_answers_the_closed_loop_replays_the_log_and_starts_over_at_the_end() {
        let s = scenes(0);
        let mut cl = ClosedLoop::new(&s);
        for k in 0..s.scenario.ticks {
            let scene = cl.scene();
            assert_eq!(scene.episode, 0);
            let (a, b) = (scene.ego_now(), s.scenes[k].ego_now());
            assert!(
                (a.x - b.x).abs() < 1e-3 && (a.y - b.y).abs() < 1e-3,
                "tick {k}"
            );
            cl.advance(None);
        }
        assert_eq!(cl.lap, 1);
        let again = cl.scene();
        assert_eq!(again.episode, 1);
        assert_eq!(again.ego_now().x, s.scenes[0].ego_now().x);
    }

    #[test]
    fn padding_reaches_the_requested_count_and_keeps_out_of_the_egos_corridor() {
        let s = scenes(32);
        assert_eq!(s.agents_min, 32);
        for (k, scene) in s.scenes.iter().enumerate() {
            for a in scene.agents().iter().filter(|a| a.id >= 1_000_000) {
                assert!(
                    !in_ego_corridor(scene, a),
                    "tick {k}: copy {} in the corridor",
                    a.id
                );
            }
        }
    }
}
