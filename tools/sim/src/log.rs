//! The scenario log: every road user's recorded drive, the ego's being the expert's.
//!
//! It is produced once per scenario by driving the traffic model and the expert together
//! (traffic reacts to the expert ego), with the warm-up before tick 0 so the first scene has a
//! full history. Non-reactive agents replay it; the `log` planner replays its ego part; the
//! expert's progress along it is the reference of the progress metric; the dataset samples it.

use vigil_interfaces::AgentKind;

use crate::agent::{AgentState, EgoShape, EgoState};
use crate::expert::{Expert, ExpertConfig};
use crate::geom::wrap;
use crate::scenario::{DT, Scenario, WARMUP_TICKS};
use crate::tracker::{Tracker, from_trajectory, to_trajectory};
use crate::traffic::{EgoView, Traffic};

/// One agent's recorded drive: states on consecutive log indices from `first`.
#[derive(Debug, Clone)]
pub struct Track {
    pub id: u32,
    pub kind: AgentKind,
    pub length: f64,
    pub width: f64,
    pub first: usize,
    pub states: Vec<AgentState>,
}

impl Track {
    /// The state at log index `i`, if the agent existed then.
    pub fn at(&self, i: usize) -> Option<&AgentState> {
        i.checked_sub(self.first).and_then(|k| self.states.get(k))
    }
    /// Last log index with a state.
    pub fn last(&self) -> usize {
        self.first + self.states.len() - 1
    }
}

/// A whole log. Log index `i` is scenario tick `i − WARMUP_TICKS`.
#[derive(Debug, Clone)]
pub struct Log {
    pub ego: Vec<EgoState>,
    /// Agents present at each log index, sorted by id.
    pub frames: Vec<Vec<AgentState>>,
    /// Tracks sorted by id.
    pub tracks: Vec<Track>,
}

impl Log {
    /// The track with `id`.
    pub fn track(&self, id: u32) -> Option<&Track> {
        self.tracks
            .binary_search_by_key(&id, |t| t.id)
            .ok()
            .map(|i| &self.tracks[i])
    }
    /// Number of log indices.
    pub fn len(&self) -> usize {
        self.ego.len()
    }
    pub fn is_empty(&self) -> bool {
        self.ego.is_empty()
    }
}

/// Find an agent by id in a frame sorted by id.
pub fn find(frame: &[AgentState], id: u32) -> Option<&AgentState> {
    frame
        .binary_search_by_key(&id, |a| a.id)
        .ok()
        .map(|i| &frame[i])
}

/// The ego's state at the scenario start of its log.
pub fn ego_start(scn: &Scenario) -> EgoState {
    let lane = scn.net.lane(scn.ego.lane);
    let p = lane.path.point_at(scn.ego.s);
    let k = lane.path.curvature_at(scn.ego.s);
    EgoState {
        x: p.x,
        y: p.y,
        yaw: wrap(lane.path.heading_at(scn.ego.s)),
        v: scn.ego.v,
        a: 0.0,
        steer: (scn.ego.wheelbase * k).atan(),
    }
}

/// Drive the scenario with the traffic model and the expert and record it.
pub fn generate(scn: &Scenario) -> Log {
    generate_with(scn, |_| {})
}

/// The world of a log generation at one log index, before anything moves: what a fork
/// (`crate::recovery`) copies to drive on from there differently.
pub struct WorldAt<'a> {
    pub i: usize,
    pub traffic: &'a Traffic,
    pub expert: &'a Expert,
    pub ego: &'a EgoState,
}

/// [`generate`], calling `at` at every log index before the world steps (the log is the same).
pub fn generate_with(scn: &Scenario, mut at: impl FnMut(&WorldAt<'_>)) -> Log {
    let net = &scn.net;
    let shape = EgoShape {
        length: scn.ego.length,
        width: scn.ego.width,
        wheelbase: scn.ego.wheelbase,
    };
    let mut traffic = Traffic::new(scn);
    let mut expert = Expert::new(scn, ExpertConfig::default());
    let tracker = Tracker::new(shape);
    let mut ego = ego_start(scn);
    let n = scn.log_len();
    let mut egos = Vec::with_capacity(n);
    let mut frames = Vec::with_capacity(n);
    for i in 0..n {
        let t = Scenario::time(i as i64 - WARMUP_TICKS as i64);
        let mut agents = traffic.states(net, t);
        agents.sort_by_key(|a| a.id);
        egos.push(ego);
        if i + 1 == n {
            frames.push(agents);
            break;
        }
        at(&WorldAt {
            i,
            traffic: &traffic,
            expert: &expert,
            ego: &ego,
        });
        let plan = expert.plan(net, t, &ego, &agents, &scn.obstacles);
        // Through the wire format, exactly as the `expert` planner hands it to the tracker,
        // so the closed-loop expert reproduces its own log.
        let points = from_trajectory(&to_trajectory(&plan.points, 0));
        let next = tracker.step(&ego, &points, 0.0, DT);
        traffic.step(net, t, DT, Some(&EgoView { state: ego, shape }), &agents);
        frames.push(agents);
        ego = next;
    }
    let mut tracks: Vec<Track> = vec![];
    for (i, f) in frames.iter().enumerate() {
        for a in f {
            match tracks.iter_mut().find(|t| t.id == a.id) {
                Some(t) if t.last() + 1 == i => t.states.push(*a),
                Some(_) => {} // a re-appearance would be a new track; ids are never reused
                None => tracks.push(Track {
                    id: a.id,
                    kind: a.kind,
                    length: a.length,
                    width: a.width,
                    first: i,
                    states: vec![*a],
                }),
            }
        }
    }
    tracks.sort_by_key(|t| t.id);
    Log {
        ego: egos,
        frames,
        tracks,
    }
}
