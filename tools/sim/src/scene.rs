//! Building the `SceneInput` the service sees at each tick, from the simulator's state.
//!
//! Lanes within [`LANE_RANGE`] of the ego are sampled into lane points (route lanes first, then
//! crosswalks, then the rest by distance, up to `MAX_LANE_POINTS`), agents within
//! [`AGENT_RANGE`] get their full 21-step history with validity bits, parked cars are
//! `obstacles`.

use vigil_interfaces::scene::{LaneAdded, LaneDesc, Pose, SceneBuilder, nearest, order};
use vigil_interfaces::*;

use crate::agent::{AgentState, EgoState};
use crate::geom::wrap;
use crate::road::RoadNetwork;
use crate::scenario::{ObstacleInit, Scenario};

/// Lanes closer than this to the ego enter the scene, metres.
pub const LANE_RANGE: f64 = 100.0;
/// Agents closer than this to the ego enter the scene, metres.
pub const AGENT_RANGE: f64 = 80.0;
/// Lane id offset of crosswalks (lane ids are indices of the network's lanes).
pub const CROSSWALK_ID_BASE: u32 = 100_000;

/// Scene time of log index `i`: index 0 is time 0.
pub fn scene_time_ns(i: usize) -> i64 {
    i as i64 * DT_NS
}

fn pose(x: f64, y: f64, yaw: f64, v: f64) -> Pose {
    Pose {
        x,
        y,
        yaw: wrap(yaw),
        v,
    }
}

/// Everything the scene of one tick is made of.
pub struct SceneSource<'a> {
    pub scenario: &'a Scenario,
    /// Ego states of the last `HISTORY` ticks, oldest first, the last being now (fewer at the
    /// start of a log: the missing steps are invalid).
    pub ego_hist: &'a [EgoState],
    /// Agent frames of the same ticks, each sorted by id.
    pub frames: &'a [&'a [AgentState]],
    pub obstacles: &'a [ObstacleInit],
    pub time_ns: i64,
}

/// Build the scene into `out` (overwritten entirely).
pub fn build_into(src: &SceneSource<'_>, out: &mut SceneInput) {
    let scn = src.scenario;
    let net: &RoadNetwork = &scn.net;
    let mut b = SceneBuilder::new(out, src.time_ns, scn.index);
    let n = src.ego_hist.len().min(HISTORY);
    let pad = HISTORY - n;
    let now = *src.ego_hist.last().expect("ego history is empty");
    let hist: Vec<Pose> = src.ego_hist[src.ego_hist.len() - n..]
        .iter()
        .map(|e| pose(e.x, e.y, e.yaw, e.v))
        .collect();
    b.ego(
        [scn.ego.length, scn.ego.width, scn.ego.wheelbase],
        now.a,
        now.steer,
        &hist,
    );
    let ep = now.pos();

    // Agents: the nearest, with their history where the log has them.
    let frames = &src.frames[src.frames.len() - n..];
    let current = frames[n - 1];
    let near = nearest(
        [ep.x, ep.y],
        AGENT_RANGE,
        MAX_AGENTS,
        current.iter().enumerate().map(|(i, a)| (i, [a.x, a.y])),
    );
    for i in near {
        let a = &current[i];
        b.agent(a.id, a.kind, [a.length, a.width], |k| {
            let f = frames.get(k.checked_sub(pad)?)?;
            crate::log::find(f, a.id).map(|s| pose(s.x, s.y, s.yaw, s.v))
        });
    }

    // Lane points: route lanes in route order, crosswalks, then other lanes by distance.
    let mut lanes: Vec<(u8, f64, u32)> = vec![];
    for l in &net.lanes {
        let d = l.path.bounds_distance(ep);
        if d > LANE_RANGE {
            continue;
        }
        match scn.route.iter().position(|&r| r == l.id) {
            Some(k) => lanes.push((0, k as f64, l.id)),
            None => lanes.push((2, d, l.id)),
        }
    }
    for (ci, cw) in net.crosswalks.iter().enumerate() {
        let d = cw.path.bounds_distance(ep);
        if d <= LANE_RANGE {
            lanes.push((1, d, CROSSWALK_ID_BASE + ci as u32));
        }
    }
    order(&mut lanes);
    let t = crate::scenario::Scenario::time(0)
        + (src.time_ns - scene_time_ns(crate::scenario::WARMUP_TICKS)) as f64 * 1e-9;
    for &(_, _, id) in &lanes {
        let (pts, hw, desc) = if id >= CROSSWALK_ID_BASE {
            let cw = &net.crosswalks[(id - CROSSWALK_ID_BASE) as usize];
            let desc = LaneDesc {
                id,
                speed_limit: 0.0,
                flags: 0,
                light: LightState::None,
                kind: LaneKind::Crosswalk,
            };
            let pts = cw.path.sample(crate::road::SCENE_POINT_SPACING);
            (pts, cw.half_width, desc)
        } else {
            let l = net.lane(id);
            let mut flags = 0;
            if scn.route.contains(&id) {
                flags |= lane_flags::ROUTE;
            }
            if l.intersection {
                flags |= lane_flags::INTERSECTION;
            }
            if l.stop_line {
                flags |= lane_flags::STOP_LINE;
            }
            let light = l
                .light
                .map_or(LightState::None, |li| net.lights[li].state(t));
            let desc = LaneDesc {
                id,
                speed_limit: l.speed_limit as f32,
                flags,
                light,
                kind: l.kind,
            };
            (l.samples.clone(), l.half_width, desc)
        };
        let pts: Vec<[f64; 2]> = pts.iter().map(|p| [p.x, p.y]).collect();
        if b.lane(&desc, &pts, |_| hw as f32, LANE_RANGE) == LaneAdded::Full {
            break;
        }
    }

    // Route: the route's ids present among the lane points; the goal at the route's end.
    b.route(&scn.route);
    if let Some(&last) = scn.route.last() {
        let g = net.lane(last).path.end();
        b.goal([g.x, g.y]);
    }

    // Parked vehicles are obstacles.
    let near = nearest(
        [ep.x, ep.y],
        LANE_RANGE,
        MAX_OBSTACLES,
        src.obstacles
            .iter()
            .enumerate()
            .map(|(i, o)| (i, [o.bbox.c.x, o.bbox.c.y])),
    );
    for i in near {
        let o = &src.obstacles[i];
        b.obstacle(Obstacle {
            x: o.bbox.c.x as f32,
            y: o.bbox.c.y as f32,
            yaw: wrap(o.bbox.yaw) as f32,
            length: (2.0 * o.bbox.hl) as f32,
            width: (2.0 * o.bbox.hw) as f32,
            kind: o.kind as u32,
        });
    }
}

/// Build a fresh scene (allocates).
pub fn build(src: &SceneSource<'_>) -> Box<SceneInput> {
    let mut s = boxed_zeroed::<SceneInput>();
    build_into(src, &mut s);
    s
}
