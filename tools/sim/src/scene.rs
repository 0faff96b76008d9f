//! Building the `SceneInput` the service sees at each tick, from the simulator's state.
//!
//! Lanes within [`LANE_RANGE`] of the ego are sampled into lane points (route lanes first, then
//! crosswalks, then the rest by distance, up to `MAX_LANE_POINTS`), agents within
//! [`AGENT_RANGE`] get their full 21-step history with validity bits, parked cars are
//! `obstacles`.

use vigil_interfaces::*;

use crate::agent::{AgentState, EgoShape, EgoState};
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

fn state(x: f64, y: f64, yaw: f64, v: f64) -> vigil_interfaces::AgentState {
    let yaw = wrap(yaw);
    vigil_interfaces::AgentState {
        x: x as f32,
        y: y as f32,
        yaw: yaw as f32,
        vx: (v * yaw.cos()) as f32,
        vy: (v * yaw.sin()) as f32,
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
    *out = bytemuck::Zeroable::zeroed();
    let scn = src.scenario;
    let net: &RoadNetwork = &scn.net;
    let shape = EgoShape {
        length: scn.ego.length,
        width: scn.ego.width,
        wheelbase: scn.ego.wheelbase,
    };
    let n = src.ego_hist.len().min(HISTORY);
    let pad = HISTORY - n;
    for k in 0..HISTORY {
        out.history_time_ns[k] = src.time_ns - (HISTORY - 1 - k) as i64 * DT_NS;
    }
    let now = *src.ego_hist.last().expect("ego history is empty");
    out.ego.length = shape.length as f32;
    out.ego.width = shape.width as f32;
    out.ego.wheelbase = shape.wheelbase as f32;
    out.ego.accel = now.a as f32;
    out.ego.steer = now.steer as f32;
    for (j, e) in src.ego_hist[src.ego_hist.len() - n..].iter().enumerate() {
        out.ego.history[pad + j] = state(e.x, e.y, e.yaw, e.v);
        out.ego.valid |= 1 << (pad + j);
    }
    let ep = now.pos();

    // Agents.
    let frames = &src.frames[src.frames.len() - n..];
    let current = frames[n - 1];
    let mut near: Vec<(f64, usize)> = current
        .iter()
        .enumerate()
        .filter_map(|(i, a)| {
            let d = a.pos().distance(ep);
            (d <= AGENT_RANGE).then_some((d, i))
        })
        .collect();
    near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    near.truncate(MAX_AGENTS);
    for (slot, &(_, i)) in near.iter().enumerate() {
        let a = &current[i];
        let o = &mut out.agents[slot];
        o.id = a.id;
        o.kind = a.kind as u8;
        o.length = a.length as f32;
        o.width = a.width as f32;
        for (j, f) in frames.iter().enumerate() {
            if let Some(s) = crate::log::find(f, a.id) {
                o.history[pad + j] = state(s.x, s.y, s.yaw, s.v);
                o.valid |= 1 << (pad + j);
            }
        }
    }
    out.num_agents = near.len() as u32;

    // Lane points: route lanes in route order, crosswalks, then other lanes by distance.
    let mut order: Vec<(u8, f64, u32)> = vec![];
    for l in &net.lanes {
        let d = l.path.bounds_distance(ep);
        if d > LANE_RANGE {
            continue;
        }
        let on_route = scn.route.iter().position(|&r| r == l.id);
        match on_route {
            Some(k) => order.push((0, k as f64, l.id)),
            None => order.push((2, d, l.id)),
        }
    }
    for (ci, cw) in net.crosswalks.iter().enumerate() {
        let d = cw.path.bounds_distance(ep);
        if d <= LANE_RANGE {
            order.push((1, d, CROSSWALK_ID_BASE + ci as u32));
        }
    }
    order.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)).then(a.2.cmp(&b.2)));
    let t = crate::scenario::Scenario::time(0)
        + (src.time_ns - scene_time_ns(crate::scenario::WARMUP_TICKS)) as f64 * 1e-9;
    let mut np = 0usize;
    let mut present: Vec<u32> = vec![];
    for &(_, _, id) in &order {
        if np >= MAX_LANE_POINTS {
            break;
        }
        let (pts, hw, limit, flags, light, kind): (Vec<_>, f64, f64, u8, LightState, LaneKind) =
            if id >= CROSSWALK_ID_BASE {
                let cw = &net.crosswalks[(id - CROSSWALK_ID_BASE) as usize];
                (
                    cw.path.sample(crate::road::SCENE_POINT_SPACING),
                    cw.half_width,
                    0.0,
                    0,
                    LightState::None,
                    LaneKind::Crosswalk,
                )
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
                (
                    l.samples.clone(),
                    l.half_width,
                    l.speed_limit,
                    flags,
                    light,
                    l.kind,
                )
            };
        // The contiguous run of points within range.
        let inside: Vec<usize> = (0..pts.len())
            .filter(|&k| pts[k].distance(ep) <= LANE_RANGE)
            .collect();
        let (Some(&first), Some(&last)) = (inside.first(), inside.last()) else {
            continue;
        };
        let take = (last - first + 1).min(MAX_LANE_POINTS - np);
        if take < 2 && last > first {
            break;
        }
        for (k, p) in pts[first..first + take].iter().enumerate() {
            let lp = &mut out.lane_points[np];
            lp.x = p.x as f32;
            lp.y = p.y as f32;
            lp.lane_id = id;
            lp.half_width = hw as f32;
            lp.speed_limit = limit as f32;
            lp.flags = flags
                | if k + 1 == take {
                    lane_flags::LANE_END
                } else {
                    0
                };
            lp.light = light as u8;
            lp.kind = kind as u8;
            np += 1;
        }
        present.push(id);
    }
    out.num_lane_points = np as u32;

    // Route: the route's ids present among the lane points.
    let mut nr = 0;
    for &r in &scn.route {
        if nr < MAX_ROUTE && present.contains(&r) {
            out.route[nr] = r;
            nr += 1;
        }
    }
    out.num_route = nr as u32;
    if let Some(&last) = scn.route.last() {
        let g = net.lane(last).path.end();
        out.has_goal = 1;
        out.goal = [g.x as f32, g.y as f32];
    }

    // Parked vehicles are obstacles.
    let mut obs: Vec<(f64, usize)> = src
        .obstacles
        .iter()
        .enumerate()
        .filter_map(|(i, o)| {
            let d = o.bbox.c.distance(ep);
            (d <= LANE_RANGE).then_some((d, i))
        })
        .collect();
    obs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    obs.truncate(MAX_OBSTACLES);
    for (k, &(_, i)) in obs.iter().enumerate() {
        let o = &src.obstacles[i];
        out.obstacles[k] = Obstacle {
            x: o.bbox.c.x as f32,
            y: o.bbox.c.y as f32,
            yaw: wrap(o.bbox.yaw) as f32,
            length: (2.0 * o.bbox.hl) as f32,
            width: (2.0 * o.bbox.hw) as f32,
            kind: o.kind as u32,
        };
    }
    out.num_obstacles = obs.len() as u32;
    out.episode = scn.index;
}

/// Build a fresh scene (allocates).
pub fn build(src: &SceneSource<'_>) -> Box<SceneInput> {
    let mut s = boxed_zeroed::<SceneInput>();
    build_into(src, &mut s);
    s
}
