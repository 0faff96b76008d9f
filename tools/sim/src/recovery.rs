//! Training samples off the expert's own path, against covariate shift.
//!
//! A network trained only on the expert's states has never seen the states its own errors lead
//! to, so it does not know how to come back. Two sources of such states, both labelled by the
//! expert planning from where the vehicle actually is:
//!
//! - **Perturbed forks** ([`forks`]): during the log's generation the whole world (traffic
//!   model, expert, ego) is copied at a log index; in the copy the ego is pushed off the
//!   expert's path for [`PERTURB_TICKS`] (a lateral drift and a speed error, the way a
//!   tracking or actuation error would do it, so its history is kinematically real and the
//!   traffic reacts to it), then the expert drives [`HORIZON`] ticks from there. The sample's
//!   scene is the copy's at the end of the drift, its label the expert's recovery and what the
//!   traffic did meanwhile — which also shows the network surrounding vehicles reacting to an
//!   ego that enters their way.
//! - **Visited states** ([`relabel`]): a closed-loop run of a planner (the network under test)
//!   visits states; at each window the expert, brought to the same internal state, drives from
//!   the visited state with the agents reacting ([`crate::reactive`]); that drive is the label
//!   (one round of DAgger).

use vigil_interfaces::*;
use vigil_model::dataset::Meta;
use vigil_model::features;

use crate::agent::{AgentState, EgoShape, EgoState};
use crate::dataset::{Sample, target_with};
use crate::expert::{Expert, ExpertConfig};
use crate::geom::{left, smoothstep};
use crate::log::{Log, WorldAt, find, generate_with};
use crate::reactive::Reactive;
use crate::rng::Pcg32;
use crate::scenario::{DT, Scenario, WARMUP_TICKS};
use crate::scene::{SceneSource, build_into, scene_time_ns};
use crate::tracker::{Tracker, from_trajectory, to_trajectory};
use crate::traffic::{EgoView, Traffic};

/// Ticks the ego is pushed off the expert's path before the sample (its whole history).
pub const PERTURB_TICKS: usize = HISTORY - 1;
/// Largest lateral drift, m (about half a lane: the ego straddles the lane line).
pub const MAX_LATERAL: f64 = 1.8;
/// Smallest lateral drift of a perturbed copy, m.
pub const MIN_LATERAL: f64 = 0.3;
/// Speed error at the end of the drift, as a factor of the expert's speed.
pub const SPEED_FACTOR: (f64, f64) = (0.7, 1.25);

/// How one fork pushes the ego off its path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Perturbation {
    /// Lateral offset reached at the end of the drift, m (positive: to the left).
    pub lateral: f64,
    /// Speed factor reached at the end of the drift.
    pub speed: f64,
}

impl Perturbation {
    /// The seeded perturbation of copy `copy` of the window at log index `i` of scenario
    /// `seed`.
    pub fn draw(seed: u32, i: usize, copy: usize) -> Self {
        let mut rng = Pcg32::new((seed as u64) << 20 | i as u64, 0x7EC0_0000 + copy as u64);
        let mag = rng.range(MIN_LATERAL, MAX_LATERAL);
        let lateral = if rng.chance(0.5) { mag } else { -mag };
        let speed = rng.range(SPEED_FACTOR.0, SPEED_FACTOR.1);
        Self { lateral, speed }
    }
}

/// A forked drive: log indices `start..=start + PERTURB_TICKS + HORIZON`.
#[derive(Debug, Clone)]
pub struct Fork {
    pub start: usize,
    pub perturbation: Perturbation,
    pub ego: Vec<EgoState>,
    /// Agents at each index, sorted by id.
    pub frames: Vec<Vec<AgentState>>,
}

impl Fork {
    /// The log index of the sample (the end of the drift).
    pub fn now(&self) -> usize {
        self.start + PERTURB_TICKS
    }
}

fn shape_of(scn: &Scenario) -> EgoShape {
    scn.ego_shape()
}

/// Drive a copy of the world from log index `start`: `PERTURB_TICKS` ticks pushed off the path,
/// then `HORIZON` ticks of the expert, the traffic model reacting throughout.
fn drive_fork(scn: &Scenario, at: &WorldAt<'_>, p: Perturbation, tracker: &Tracker) -> Fork {
    let net = &scn.net;
    let shape = shape_of(scn);
    let mut traffic: Traffic = at.traffic.clone();
    let mut expert: Expert = at.expert.clone();
    let mut ego = *at.ego;
    let n = PERTURB_TICKS + HORIZON;
    let mut egos = Vec::with_capacity(n + 1);
    let mut frames = Vec::with_capacity(n + 1);
    // Per-tick speed factor so that the product over the drift is `p.speed`.
    let speed_step = p.speed.powf(1.0 / PERTURB_TICKS as f64);
    for k in 0..=n {
        let i = at.i + k;
        let t = Scenario::time(i as i64 - WARMUP_TICKS as i64);
        let mut agents = traffic.states(net, t);
        agents.sort_by_key(|a| a.id);
        egos.push(ego);
        if k == n {
            frames.push(agents);
            break;
        }
        let plan = expert.plan(net, t, &ego, &agents, &scn.obstacles);
        let mut points = from_trajectory(&to_trajectory(&plan.points, 0));
        if k < PERTURB_TICKS {
            // Track the expert's path shifted sideways by where the drift should be half a
            // second from now, reaching its full size after 1.2 s so the tracker settles on it:
            // the vehicle drifts smoothly, its kinematics stay real.
            let u = ((k as f64 + 5.0) / (0.6 * PERTURB_TICKS as f64)).min(1.0);
            let off = p.lateral * smoothstep(u);
            for q in &mut points {
                let d = left(q.yaw) * off;
                q.x += d.x;
                q.y += d.y;
            }
        }
        let mut next = tracker.step(&ego, &points, 0.0, DT);
        if k < PERTURB_TICKS {
            next.v *= speed_step;
        }
        traffic.step(net, t, DT, Some(&EgoView { state: ego, shape }), &agents);
        frames.push(agents);
        ego = next;
    }
    Fork {
        start: at.i,
        perturbation: p,
        ego: egos,
        frames,
    }
}

/// The expert's log of `scn` and `copies` perturbed forks per sample window (windows at
/// `windows`, log indices whose full future the log holds).
pub fn forks(scn: &Scenario, windows: &[usize], copies: usize) -> (Log, Vec<Fork>) {
    let tracker = Tracker::new(shape_of(scn));
    let mut out = vec![];
    let log = generate_with(scn, |at| {
        // A fork starts where its history starts, so the whole history is the drift.
        if copies == 0 || !windows.contains(&(at.i + PERTURB_TICKS)) {
            return;
        }
        for c in 0..copies {
            let p = Perturbation::draw(scn.seed, at.i + PERTURB_TICKS, c);
            out.push(drive_fork(scn, at, p, &tracker));
        }
    });
    (log, out)
}

/// A sample from an ego history and agent frames around log index `now` (`ego[j]`, `frames[j]`
/// at log index `first + j`, covering the history before `now` and `HORIZON` ticks after).
fn sample_from(
    scn: &Scenario,
    first: usize,
    now: usize,
    ego: &[EgoState],
    frames: &[Vec<AgentState>],
    source: u32,
    rules: features::Rules,
) -> Sample {
    let k = now - first;
    let h0 = (k + 1).saturating_sub(HISTORY);
    let refs: Vec<&[AgentState]> = frames[h0..=k].iter().map(|f| f.as_slice()).collect();
    let src = SceneSource {
        scenario: scn,
        ego_hist: &ego[h0..=k],
        frames: &refs,
        obstacles: &scn.obstacles,
        time_ns: scene_time_ns(now),
    };
    let mut scene: Box<SceneInput> = boxed_zeroed();
    build_into(&src, &mut scene);
    let mut input: Box<ModelInput> = boxed_zeroed();
    let mut scratch = features::Scratch::new(rules);
    features::build_into(&scene, &mut input, &mut scratch);
    let target = target_with(
        &input,
        |h| ego.get(k + h).map(|e| (e.x, e.y)),
        |id, h| {
            frames
                .get(k + h)
                .and_then(|f| find(f, id))
                .map(|a| (a.x, a.y))
        },
    );
    Sample {
        input,
        target,
        meta: Meta {
            seed: scn.seed,
            scenario_type: scn.kind.index() as u32,
            tick: (now - WARMUP_TICKS) as u32,
            source,
        },
    }
}

/// The samples of a scenario's perturbed forks, featurised with `rules`.
pub fn fork_samples(scn: &Scenario, forks: &[Fork], rules: features::Rules) -> Vec<Sample> {
    forks
        .iter()
        .map(|f| {
            let (e, fr) = (&f.ego, &f.frames);
            sample_from(scn, f.start, f.now(), e, fr, Meta::PERTURBED, rules)
        })
        .collect()
}

/// One round of DAgger on a closed-loop run: at each window `i` (log indices), the visited ego
/// history `visited[..=i]` and agents `frames[..=i]` (indexed by log index, as the run saw
/// them) make the scene, and the expert — replayed along the visited states so its lane and
/// light decisions are the ones it would have made there — drives `HORIZON` ticks from the
/// visited state with the agents reacting from the log: that drive is the label.
pub fn relabel(
    scn: &Scenario,
    log: &Log,
    visited: &[EgoState],
    frames: &[Vec<AgentState>],
    windows: &[usize],
    rules: features::Rules,
) -> Vec<Sample> {
    let net = &scn.net;
    let shape = shape_of(scn);
    let tracker = Tracker::new(shape);
    let mut expert = Expert::new(scn, ExpertConfig::default());
    let mut out = vec![];
    let last = visited.len().min(frames.len());
    for i in 0..last {
        let t = Scenario::time(i as i64 - WARMUP_TICKS as i64);
        if windows.contains(&i) && i + HORIZON < log.len() {
            let mut e = expert.clone();
            let mut reactive = Reactive::new(log, i);
            let mut ego = visited[i];
            let mut drive = visited[..=i].to_vec();
            let mut seen: Vec<Vec<AgentState>> = frames[..=i].to_vec();
            for k in 0..HORIZON {
                let j = i + k;
                let agents = if k == 0 {
                    frames[i].clone()
                } else {
                    reactive.states(log, j)
                };
                let tj = Scenario::time(j as i64 - WARMUP_TICKS as i64);
                let plan = e.plan(net, tj, &ego, &agents, &scn.obstacles);
                let points = from_trajectory(&to_trajectory(&plan.points, 0));
                let next = tracker.step(&ego, &points, 0.0, DT);
                reactive.step(log, j, &ego, &shape);
                seen.push(reactive.states(log, j + 1));
                drive.push(next);
                ego = next;
            }
            out.push(sample_from(scn, 0, i, &drive, &seen, Meta::DAGGER, rules));
        }
        // Bring the expert's own state along the visited path (its plan is not used here).
        expert.plan(net, t, &visited[i], &frames[i], &scn.obstacles);
    }
    out
}
