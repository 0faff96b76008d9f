//! Featurisation: `SceneInput` → `ModelInput`, the network's padded, masked view of a scene.
//!
//! This is the one place that decides what the network sees: which surrounding agents take the
//! 32 slots, which lane points, route points and obstacles, and every neighbourhood (nearest
//! agents, lane points, obstacles per agent). The encoder runs it every tick and `vigil dataset`
//! runs it on simulated logs, so training and serving cannot drift apart; the PyTorch model
//! reads these arrays as they are and never recomputes a neighbourhood, so the Rust and Python
//! forward passes see the same graph. Selection is by distance with ties broken by index
//! (stable sorts), hence deterministic.
//!
//! Allocation: `build_into` writes into a caller's `ModelInput` and uses a [`Scratch`] sized
//! once, so the per-tick path allocates nothing.
//!
//! **Rules are versioned** ([`Rules`]): a checkpoint must see at run time exactly what it was
//! trained on, and the shipped v1 checkpoint's closed-loop result must stay reproducible bit
//! for bit, so the rules are a value that comes from the model (`model.json` `features`,
//! absent = v1) and that `vigil dataset --features` chooses for an export. `V1` is the
//! featuriser of commit b512df3, byte for byte (a fixture made by that commit's code holds it
//! to that); `V2` adds the ego's own neighbour rules and a sparser route (see [`Rules::V2`]).

#![forbid(unsafe_code)]

use serde::{Deserialize, Serialize};
use vigil_interfaces::*;

/// Which featurisation rules to apply (`model.json` key `features`: `"v1"` | `"v2"`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Rules {
    /// The rules of b512df3, what the shipped v1 checkpoint was trained on: every agent,
    /// the ego included, takes its neighbours by current distance (agents within `AA_RADIUS`,
    /// obstacles within `OBS_RADIUS`); the route is every route lane point from two behind the
    /// ego's nearest on, at most `MODEL_ROUTE` (64, 2.5 m apart in the simulator).
    #[default]
    V1,
    /// The ego ranks its agent neighbours by closest approach under constant velocity over 3 s
    /// and its obstacles (within `SV_RADIUS`) by distance to the route ahead, so what it may
    /// meet comes first; the route keeps every second route point counted from the ego's
    /// nearest one (5 m apart in the simulator) plus every stop-line point (`STOP_LINE` with
    /// `LANE_END`, whatever its parity, so no stop line is lost), from the kept point before
    /// the nearest on, at most [`ROUTE_V2`] points. The route reaches as far ahead as v1's and
    /// the decoder's route attention, the ego's largest cost, has half the keys.
    V2,
}

impl Rules {
    /// The name used in `model.json` and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Rules::V1 => "v1",
            Rules::V2 => "v2",
        }
    }
}

impl std::str::FromStr for Rules {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "v1" => Ok(Rules::V1),
            "v2" => Ok(Rules::V2),
            _ => Err(format!("feature rules `{s}`: expected v1 or v2")),
        }
    }
}

impl std::fmt::Display for Rules {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Route points the v2 rules keep at most (v1: `MODEL_ROUTE` = 64).
pub const ROUTE_V2: usize = 32;
const _: () = assert!(ROUTE_V2 <= MODEL_ROUTE);

/// Reusable buffers for [`build_into`], and the rules it applies. There is deliberately no
/// `Default`: whoever featurises must say which model's rules (usually `Model::features`).
#[derive(Debug)]
pub struct Scratch {
    rules: Rules,
    order: Vec<(f32, u32)>,
    route_pts: Vec<u32>,
}

impl Scratch {
    /// Buffers for featurising with `rules`.
    pub fn new(rules: Rules) -> Self {
        Self {
            rules,
            order: Vec::with_capacity(MAX_LANE_POINTS.max(MAX_AGENTS)),
            route_pts: Vec::with_capacity(MAX_LANE_POINTS),
        }
    }

    /// The rules [`build_into`] applies with this scratch.
    pub fn rules(&self) -> Rules {
        self.rules
    }
}

/// Build a fresh `ModelInput` with `rules` (allocates; for tools and tests).
pub fn build(scene: &SceneInput, rules: Rules) -> Box<ModelInput> {
    let mut out = boxed_zeroed::<ModelInput>();
    build_into(scene, &mut out, &mut Scratch::new(rules));
    out
}

/// Whether route point `p` marks a stop line (the route attribute `stop_line`).
fn is_stop(p: &LanePoint) -> bool {
    (p.flags & lane_flags::STOP_LINE != 0) && (p.flags & lane_flags::LANE_END != 0)
}

#[inline]
fn d2(a: [f32; 2], b: [f32; 2]) -> f32 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    dx * dx + dy * dy
}

/// Sort `(distance², index)` pairs by distance, ties by index: the same order every time.
fn sort_by_distance(v: &mut [(f32, u32)]) {
    v.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
}

/// Lane-direction vector of point `j` of the scene: to the next point of the same lane, or
/// from the previous one at a lane's end; zero for a single-point lane.
fn lane_dir(points: &[LanePoint], j: usize) -> [f32; 2] {
    let p = &points[j];
    let end = p.flags & lane_flags::LANE_END != 0;
    if !end && j + 1 < points.len() && points[j + 1].lane_id == p.lane_id {
        return [points[j + 1].x - p.x, points[j + 1].y - p.y];
    }
    if j > 0
        && points[j - 1].lane_id == p.lane_id
        && points[j - 1].flags & lane_flags::LANE_END == 0
    {
        return [p.x - points[j - 1].x, p.y - points[j - 1].y];
    }
    [0.0, 0.0]
}

fn light_onehot(light: u8) -> [f32; 3] {
    match LightState::try_from(light) {
        Ok(LightState::Green) => [1.0, 0.0, 0.0],
        Ok(LightState::Yellow) => [0.0, 1.0, 0.0],
        Ok(LightState::Red) => [0.0, 0.0, 1.0],
        _ => [0.0, 0.0, 0.0],
    }
}

/// Fill `out` from `scene`. `out` is overwritten entirely.
pub fn build_into(scene: &SceneInput, out: &mut ModelInput, scratch: &mut Scratch) {
    *out = bytemuck::Zeroable::zeroed();
    out.agent_index = [-1; MODEL_AGENTS];
    out.aa_index = [[-1; K_AA]; MODEL_AGENTS];
    out.la_index = [[-1; K_LA]; MODEL_AGENTS];
    out.obs_index = [[-1; K_OBS]; MODEL_AGENTS];

    let ego = scene.ego_now();
    let origin = [ego.x, ego.y];
    out.origin = origin;
    let rel = |x: f32, y: f32| [x - origin[0], y - origin[1]];

    // --- Agents: the ego in slot 0, then the nearest surrounding agents within SV_RADIUS.
    let write_agent = |out: &mut ModelInput,
                       slot: usize,
                       valid: u32,
                       hist: &[AgentState; HISTORY],
                       attr: [f32; AGENT_ATTR]| {
        for t in 0..HISTORY {
            if valid & (1 << t) != 0 {
                out.agent_xy[slot][t] = rel(hist[t].x, hist[t].y);
                out.agent_valid[slot][t] = 1.0;
            }
        }
        out.agent_yaw[slot] = hist[HISTORY - 1].yaw;
        out.agent_attr[slot] = attr;
        out.agent_mask[slot] = 1.0;
    };
    write_agent(
        out,
        0,
        scene.ego.valid,
        &scene.ego.history,
        [scene.ego.length, scene.ego.width, 1.0, 0.0, 0.0],
    );
    out.agent_id[0] = u32::MAX;

    let order = &mut scratch.order;
    order.clear();
    for (i, a) in scene.agents().iter().enumerate() {
        if a.valid & (1 << (HISTORY - 1)) == 0 {
            continue;
        }
        let now = &a.history[HISTORY - 1];
        let d = d2([now.x, now.y], origin);
        if d <= SV_RADIUS * SV_RADIUS {
            order.push((d, i as u32));
        }
    }
    sort_by_distance(order);
    let n_sv = order.len().min(MAX_SV);
    for (slot0, &(_, i)) in order[..n_sv].iter().enumerate() {
        let slot = slot0 + 1;
        let a = &scene.agents[i as usize];
        let kind = AgentKind::try_from(a.kind).unwrap_or(AgentKind::Unknown);
        let onehot = match kind {
            AgentKind::Vehicle => [1.0, 0.0, 0.0],
            AgentKind::Pedestrian => [0.0, 1.0, 0.0],
            AgentKind::Cyclist => [0.0, 0.0, 1.0],
            AgentKind::Unknown => [0.0, 0.0, 0.0],
        };
        write_agent(
            out,
            slot,
            a.valid,
            &a.history,
            [a.length, a.width, onehot[0], onehot[1], onehot[2]],
        );
        out.agent_index[slot] = i as i32;
        out.agent_id[slot] = a.id;
    }
    let n_agents = 1 + n_sv;
    out.num_agents = n_agents as u32;

    // --- Lane points: the nearest MODEL_LANES to the ego.
    let points = scene.lane_points();
    order.clear();
    for (j, p) in points.iter().enumerate() {
        order.push((d2([p.x, p.y], origin), j as u32));
    }
    sort_by_distance(order);
    let n_lanes = order.len().min(MODEL_LANES);
    for (l, &(_, j)) in order[..n_lanes].iter().enumerate() {
        let j = j as usize;
        let p = &points[j];
        out.lane_xy[l] = rel(p.x, p.y);
        out.lane_dir[l] = lane_dir(points, j);
        let light = light_onehot(p.light);
        out.lane_attr[l] = [
            (p.flags & lane_flags::ROUTE != 0) as u8 as f32,
            (p.flags & lane_flags::INTERSECTION != 0) as u8 as f32,
            (p.kind == LaneKind::Crosswalk as u8) as u8 as f32,
            light[0],
            light[1],
            light[2],
            p.speed_limit / 10.0,
            p.half_width / 2.0,
        ];
        out.lane_mask[l] = 1.0;
    }
    out.num_lanes = n_lanes as u32;

    // --- Route: points of the route lanes in route order, from two points behind the ego's
    // nearest route point onwards.
    let route_pts = &mut scratch.route_pts;
    route_pts.clear();
    for &id in scene.route() {
        for (j, p) in points.iter().enumerate() {
            if p.lane_id == id {
                route_pts.push(j as u32);
            }
        }
    }
    if route_pts.is_empty() {
        // No route given: follow the lane the ego is nearest to.
        if let Some((j, _)) = points
            .iter()
            .enumerate()
            .filter(|(_, p)| p.kind != LaneKind::Crosswalk as u8)
            .min_by(|a, b| d2([a.1.x, a.1.y], origin).total_cmp(&d2([b.1.x, b.1.y], origin)))
        {
            let id = points[j].lane_id;
            route_pts.extend(
                points
                    .iter()
                    .enumerate()
                    .filter(|(_, p)| p.lane_id == id)
                    .map(|(k, _)| k as u32),
            );
        }
    }
    let nearest = route_pts
        .iter()
        .enumerate()
        .min_by(|a, b| {
            let pa = &points[*a.1 as usize];
            let pb = &points[*b.1 as usize];
            d2([pa.x, pa.y], origin)
                .total_cmp(&d2([pb.x, pb.y], origin))
                .then(a.0.cmp(&b.0))
        })
        .map_or(0, |(k, _)| k);
    let start = nearest.saturating_sub(2);
    // The route points taken, as indices into `route_pts` (`kept`), and the position of the
    // ego's nearest among them (`route_ahead`, where the route ahead of the ego starts).
    let mut kept = [0u32; MODEL_ROUTE];
    let (n_route, route_ahead) = match scratch.rules {
        Rules::V1 => {
            let n = (route_pts.len() - start.min(route_pts.len())).min(MODEL_ROUTE);
            for (r, k) in kept[..n].iter_mut().enumerate() {
                *k = (start + r) as u32;
            }
            (n, (nearest - start).min(n))
        }
        Rules::V2 => {
            let (mut n, mut ahead) = (0, 0);
            for k in start..route_pts.len() {
                if n == ROUTE_V2 {
                    break;
                }
                if (k % 2 == nearest % 2) || is_stop(&points[route_pts[k] as usize]) {
                    if k == nearest {
                        ahead = n;
                    }
                    kept[n] = k as u32;
                    n += 1;
                }
            }
            (n, ahead)
        }
    };
    for r in 0..n_route {
        let j = route_pts[kept[r] as usize] as usize;
        let p = &points[j];
        out.route_xy[r] = rel(p.x, p.y);
        out.route_dir[r] = lane_dir(points, j);
        let light = light_onehot(p.light);
        out.route_attr[r] = [
            light[0],
            light[1],
            light[2],
            p.speed_limit / 10.0,
            is_stop(p) as u8 as f32,
        ];
        out.route_mask[r] = 1.0;
    }
    out.num_route = n_route as u32;

    // --- Obstacles: the nearest MODEL_OBSTACLES to the ego within SV_RADIUS.
    let obstacles = scene.obstacles();
    order.clear();
    for (j, o) in obstacles.iter().enumerate() {
        let d = d2([o.x, o.y], origin);
        if d <= SV_RADIUS * SV_RADIUS {
            order.push((d, j as u32));
        }
    }
    sort_by_distance(order);
    let n_obs = order.len().min(MODEL_OBSTACLES);
    for (k, &(_, j)) in order[..n_obs].iter().enumerate() {
        let o = &obstacles[j as usize];
        out.obs_xy[k] = rel(o.x, o.y);
        out.obs_yaw[k] = o.yaw;
        out.obs_size[k] = [o.length, o.width];
        out.obs_mask[k] = 1.0;
    }
    out.num_obstacles = n_obs as u32;

    // --- Neighbourhoods of every agent, from its current position; under the v2 rules the
    // ego's by what it may meet: agents by closest approach over 3 s (`ego_approach`, every
    // agent in the model), obstacles within SV_RADIUS by distance to the route ahead
    // (`ego_obstacle_key`).
    let ego_rules = scratch.rules == Rules::V2;
    for i in 0..n_agents {
        let p = out.agent_xy[i][HISTORY - 1];
        order.clear();
        for j in 0..n_agents {
            if j != i {
                let d = d2(out.agent_xy[j][HISTORY - 1], p);
                // The ego ranks every agent in the model (all within SV_RADIUS).
                if i == 0 && ego_rules {
                    order.push((ego_approach(out, j), j as u32));
                } else if d <= AA_RADIUS * AA_RADIUS {
                    order.push((d, j as u32));
                }
            }
        }
        sort_by_distance(order);
        for (k, &(_, j)) in order.iter().take(K_AA).enumerate() {
            out.aa_index[i][k] = j as i32;
        }

        order.clear();
        for l in 0..n_lanes {
            let d = d2(out.lane_xy[l], p);
            if d <= LA_RADIUS * LA_RADIUS {
                order.push((d, l as u32));
            }
        }
        sort_by_distance(order);
        for (k, &(_, l)) in order.iter().take(K_LA).enumerate() {
            out.la_index[i][k] = l as i32;
        }

        order.clear();
        for o in 0..n_obs {
            let d = d2(out.obs_xy[o], p);
            if i == 0 && ego_rules {
                if d <= SV_RADIUS * SV_RADIUS {
                    let key = ego_obstacle_key(out, o, route_ahead, n_route);
                    order.push((key, o as u32));
                }
            } else if d <= OBS_RADIUS * OBS_RADIUS {
                order.push((d, o as u32));
            }
        }
        sort_by_distance(order);
        for (k, &(_, o)) in order.iter().take(K_OBS).enumerate() {
            out.obs_index[i][k] = o as i32;
        }
    }
}

/// Seconds over which the ego's agent neighbours are ranked by closest approach.
pub const APPROACH_HORIZON: f32 = 3.0;
/// Time step of that ranking, seconds.
pub const APPROACH_STEP: f32 = 0.5;

/// Velocity of slot `i` from its last history step (0 unless both of the last two are valid).
fn velocity(out: &ModelInput, i: usize) -> [f32; 2] {
    let v = &out.agent_valid[i];
    if v[HISTORY - 1] == 0.0 || v[HISTORY - 2] == 0.0 {
        return [0.0, 0.0];
    }
    let (a, b) = (out.agent_xy[i][HISTORY - 1], out.agent_xy[i][HISTORY - 2]);
    [(a[0] - b[0]) / DT, (a[1] - b[1]) / DT]
}

/// The ego's ranking key of slot `j`: the squared closest approach of the two under constant
/// velocity, min over t ∈ {0, 0.5, …, 3 s} of ‖(p_j + v_j t) − (p_0 + v_0 t)‖², so a fast car
/// closing from behind or an oncoming one ranks by when it gets near, not by where it is now.
fn ego_approach(out: &ModelInput, j: usize) -> f32 {
    let (p0, pj) = (out.agent_xy[0][HISTORY - 1], out.agent_xy[j][HISTORY - 1]);
    let (v0, vj) = (velocity(out, 0), velocity(out, j));
    let (rx, ry) = (pj[0] - p0[0], pj[1] - p0[1]);
    let (ux, uy) = (vj[0] - v0[0], vj[1] - v0[1]);
    let steps = (APPROACH_HORIZON / APPROACH_STEP).round() as usize;
    let mut best = f32::INFINITY;
    for k in 0..=steps {
        let t = k as f32 * APPROACH_STEP;
        let (x, y) = (rx + ux * t, ry + uy * t);
        best = best.min(x * x + y * y);
    }
    best
}

/// Squared distance from `q` to the segment `a`–`b`.
fn seg_d2(q: [f32; 2], a: [f32; 2], b: [f32; 2]) -> f32 {
    let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
    let len2 = ex * ex + ey * ey;
    let t = if len2 > 0.0 {
        (((q[0] - a[0]) * ex + (q[1] - a[1]) * ey) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    d2(q, [a[0] + t * ex, a[1] + t * ey])
}

/// The ego's ranking key of model obstacle `o`: its squared distance to the ego or to the route
/// polyline ahead (route points `ahead..n_route`, from the ego's nearest one), whichever is
/// smaller, so a parked car on the route 40 m ahead outranks one beside the road 10 m away.
fn ego_obstacle_key(out: &ModelInput, o: usize, ahead: usize, n_route: usize) -> f32 {
    let q = out.obs_xy[o];
    let mut best = d2(q, out.agent_xy[0][HISTORY - 1]);
    if ahead < n_route {
        best = best.min(d2(q, out.route_xy[ahead]));
    }
    for r in ahead..n_route.saturating_sub(1) {
        best = best.min(seg_d2(q, out.route_xy[r], out.route_xy[r + 1]));
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use vigil_interfaces::testing::valid_scene;

    #[test]
    fn ego_first_then_nearest_agents() {
        let s = valid_scene(2_000_000_000);
        let m = build(&s, Rules::V1);
        assert_eq!(m.num_agents, 3);
        assert_eq!(m.agent_index[0], -1);
        // Agent 1 (5 m, left lane) is nearer than agent 0 (20 m ahead).
        assert_eq!(m.agent_index[1], 1);
        assert_eq!(m.agent_index[2], 0);
        assert_eq!(m.agent_id[1], 101);
        assert_eq!(m.agent_xy[0][HISTORY - 1], [0.0, 0.0]);
        assert_eq!(m.agent_xy[2][HISTORY - 1], [20.0, 0.0]);
        assert_eq!(m.agent_mask[..4], [1.0, 1.0, 1.0, 0.0]);
        assert_eq!(m.aa_index[0][..3], [1, 2, -1]);
        assert_eq!(m.num_lanes, 100);
        assert!(m.la_index[0].iter().all(|&l| l >= 0));
    }

    #[test]
    fn route_follows_route_lane_from_behind_the_ego() {
        let s = valid_scene(2_000_000_000);
        let m = build(&s, Rules::V1);
        // Route lane 1 at y = 0, points every 4 m from x = -40; the nearest to the ego is x = 0.
        assert_eq!(m.route_xy[0], [-8.0, 0.0]);
        assert_eq!(m.route_xy[2], [0.0, 0.0]);
        assert_eq!(m.num_route, 42);
        assert_eq!(m.route_dir[0], [4.0, 0.0]);
        assert_eq!(m.route_dir[41], [4.0, 0.0]);
    }

    #[test]
    fn deterministic_and_reuses_buffers() {
        let s = valid_scene(2_000_000_000);
        for rules in [Rules::V1, Rules::V2] {
            let a = build(&s, rules);
            let mut b = boxed_zeroed::<ModelInput>();
            let mut scratch = Scratch::new(rules);
            build_into(&s, &mut b, &mut scratch);
            build_into(&s, &mut b, &mut scratch);
            assert_eq!(bytemuck::bytes_of(&*a), bytemuck::bytes_of(&*b));
        }
    }

    #[test]
    fn far_agents_and_invalid_steps_are_left_out() {
        let mut s = valid_scene(2_000_000_000);
        for h in s.agents[0].history.iter_mut() {
            h.x += 100.0;
        }
        s.agents[1].valid &= !0b111;
        let m = build(&s, Rules::V1);
        assert_eq!(m.num_agents, 2);
        assert_eq!(m.agent_valid[1][..4], [0.0, 0.0, 0.0, 1.0]);
        assert_eq!(m.agent_xy[1][0], [0.0, 0.0]);
    }

    /// A scene with the ego at 10 m/s on lane y = 0 and `agents` (x, y, speed along x).
    fn scene_with(agents: &[(f32, f32, f32)]) -> Box<SceneInput> {
        let mut s = valid_scene(2_000_000_000);
        s.num_agents = agents.len() as u32;
        for (i, &(x, y, v)) in agents.iter().enumerate() {
            let a = &mut s.agents[i];
            a.id = 200 + i as u32;
            a.kind = AgentKind::Vehicle as u8;
            a.length = 4.5;
            a.width = 1.8;
            a.valid = (1u32 << HISTORY) - 1;
            for k in 0..HISTORY {
                let back = (HISTORY - 1 - k) as f32 * DT;
                a.history[k] = AgentState {
                    x: x - back * v,
                    y,
                    yaw: if v < 0.0 { std::f32::consts::PI } else { 0.0 },
                    vx: v,
                    vy: 0.0,
                };
            }
        }
        s
    }

    fn slot_of(m: &ModelInput, id: u32) -> i32 {
        (0..MODEL_AGENTS).find(|&i| m.agent_id[i] == id).unwrap() as i32
    }

    #[test]
    fn ego_neighbours_rank_by_closest_approach() {
        // Eight parked cars 7 m beside the lane, 8..29 m away; a car 45 m behind at 25 m/s
        // (closing at 15 m/s: it reaches the ego within 3 s); an oncoming car 55 m ahead in the
        // next lane at −12 m/s (closing at 22 m/s).
        let mut agents: Vec<(f32, f32, f32)> =
            (0..8).map(|k| (-6.0 + 4.0 * k as f32, 7.0, 0.0)).collect();
        agents.push((-45.0, 0.0, 25.0));
        agents.push((55.0, 3.5, -12.0));
        let m = build(&scene_with(&agents), Rules::V2);
        assert_eq!(m.num_agents, 11);
        let (fast, oncoming) = (slot_of(&m, 208), slot_of(&m, 209));
        // By current distance both would be left out (eight agents are nearer).
        let now = |j: i32| d2(m.agent_xy[j as usize][HISTORY - 1], [0.0, 0.0]);
        let nearer = (1..11)
            .filter(|&j| now(j) < now(fast).min(now(oncoming)))
            .count();
        assert_eq!(nearer, 8);
        assert_eq!(
            m.aa_index[0][0], fast,
            "the closing car comes first: {:?}",
            m.aa_index[0]
        );
        assert!(m.aa_index[0].contains(&oncoming), "{:?}", m.aa_index[0]);
        // Every other agent keeps the current-distance rule: the fast car's nearest is the ego
        // only after the parked cars it is nearer to now.
        let p = slot_of(&m, 200) as usize;
        let mut want: Vec<(f32, u32)> = (0..11)
            .filter(|&j| j != p)
            .map(|j| {
                (
                    d2(m.agent_xy[j][HISTORY - 1], m.agent_xy[p][HISTORY - 1]),
                    j as u32,
                )
            })
            .filter(|(d, _)| *d <= AA_RADIUS * AA_RADIUS)
            .collect();
        sort_by_distance(&mut want);
        let want: Vec<i32> = want.iter().take(K_AA).map(|(_, j)| *j as i32).collect();
        assert_eq!(&m.aa_index[p][..want.len()], &want[..]);
        // Deterministic with reused buffers.
        let mut b = boxed_zeroed::<ModelInput>();
        let mut scratch = Scratch::new(Rules::V2);
        build_into(&scene_with(&agents), &mut b, &mut scratch);
        build_into(&scene_with(&agents), &mut b, &mut scratch);
        assert_eq!(bytemuck::bytes_of(&*m), bytemuck::bytes_of(&*b));
    }

    #[test]
    fn ego_obstacles_rank_by_distance_to_the_route_ahead() {
        let s = obstacle_scene();
        let m = build(&s, Rules::V2);
        assert_eq!(m.num_obstacles, 5);
        let parked = (0..5).find(|&o| m.obs_xy[o] == [40.0, 0.2]).unwrap() as i32;
        assert_eq!(m.obs_index[0][0], parked, "{:?}", m.obs_index[0]);
        assert!(m.obs_index[0].iter().all(|&o| o >= 0));
        // SVs keep the OBS_RADIUS rule: the SV at (5, 3.5) is 35 m from the parked car.
        let sv = slot_of(&m, 101) as usize;
        assert!(!m.obs_index[sv].contains(&parked), "{:?}", m.obs_index[sv]);
        assert!(m.obs_index[sv].iter().any(|&o| o >= 0));
    }

    /// Four obstacles beside the road, 8..12 m from the ego; a parked car on the route lane
    /// 40 m ahead (beyond OBS_RADIUS).
    fn obstacle_scene() -> Box<SceneInput> {
        let mut s = valid_scene(2_000_000_000);
        // Four obstacles beside the road, 8..12 m from the ego; a parked car on the route
        // lane 40 m ahead (beyond OBS_RADIUS).
        let obs = [
            (2.0, 8.0),
            (-3.0, 9.0),
            (6.0, -9.0),
            (8.0, 9.0),
            (40.0, 0.2),
        ];
        for (k, &(x, y)) in obs.iter().enumerate() {
            s.obstacles[k] = Obstacle {
                x,
                y,
                yaw: 0.0,
                length: 4.5,
                width: 1.9,
                kind: 0,
            };
        }
        s.num_obstacles = obs.len() as u32;
        s
    }

    #[test]
    fn v1_rules_rank_the_ego_neighbours_by_current_distance() {
        // The scenes of the two v2 ego tests under v1: the closing and the oncoming car are
        // left out (eight agents are nearer now), the parked car on the route is beyond
        // OBS_RADIUS, and the ego's lists are those of the current-distance rule.
        let mut agents: Vec<(f32, f32, f32)> =
            (0..8).map(|k| (-6.0 + 4.0 * k as f32, 7.0, 0.0)).collect();
        agents.push((-45.0, 0.0, 25.0));
        agents.push((55.0, 3.5, -12.0));
        let m = build(&scene_with(&agents), Rules::V1);
        let (fast, oncoming) = (slot_of(&m, 208), slot_of(&m, 209));
        assert!(!m.aa_index[0].contains(&fast), "{:?}", m.aa_index[0]);
        assert!(!m.aa_index[0].contains(&oncoming), "{:?}", m.aa_index[0]);
        let mut want: Vec<(f32, u32)> = (1..11)
            .map(|j| (d2(m.agent_xy[j][HISTORY - 1], [0.0, 0.0]), j as u32))
            .collect();
        sort_by_distance(&mut want);
        let want: Vec<i32> = want.iter().take(K_AA).map(|(_, j)| *j as i32).collect();
        assert_eq!(&m.aa_index[0][..], &want[..]);

        let m = build(&obstacle_scene(), Rules::V1);
        let parked = (0..5).find(|&o| m.obs_xy[o] == [40.0, 0.2]).unwrap() as i32;
        assert!(!m.obs_index[0].contains(&parked), "{:?}", m.obs_index[0]);
        assert_eq!(m.obs_index[0], [0, 1, 2, 3]);
    }

    #[test]
    fn v2_route_keeps_every_second_point_from_the_nearest() {
        // Route lane at y = 0, points every 4 m from x = -40 (j = 0..49); the nearest to the ego
        // is j = 10 (x = 0). v1: j = 8..49 (42 points); v2: j = 8, 10, …, 48 (21 points).
        let s = valid_scene(2_000_000_000);
        let (a, b) = (build(&s, Rules::V1), build(&s, Rules::V2));
        assert_eq!(a.num_route, 42);
        assert_eq!(b.num_route, 21);
        for r in 0..21 {
            assert_eq!(b.route_xy[r], [-8.0 + 8.0 * r as f32, 0.0], "point {r}");
            assert_eq!(b.route_xy[r], a.route_xy[2 * r]);
            assert_eq!(b.route_dir[r], a.route_dir[2 * r]);
            assert_eq!(b.route_attr[r], a.route_attr[2 * r]);
            assert_eq!(b.route_mask[r], 1.0);
        }
        assert!(b.route_mask[21..].iter().all(|&m| m == 0.0));
        assert!(b.route_xy[21..].iter().all(|&p| p == [0.0, 0.0]));
        // The parity is counted from the nearest point: with the ego 4 m further on
        // (nearest j = 11), v2 starts at j = 9 and keeps the odd points.
        let mut s = valid_scene(2_000_000_000);
        for h in s.ego.history.iter_mut() {
            h.x += 4.0;
        }
        let b = build(&s, Rules::V2);
        assert_eq!(b.route_xy[0], [-8.0, 0.0]); // relative to the ego at x = 4
        assert_eq!(b.route_xy[1], [0.0, 0.0]);
        assert_eq!(b.num_route, 21); // j = 9, 11, …, 49
    }

    #[test]
    fn v2_route_keeps_stop_lines_whatever_their_parity() {
        // The route lane split at j = 25 (x = 60), an odd offset from the nearest (j = 10):
        // lane 1 ends there at a stop line, lane 3 goes on; route [1, 3].
        let mut s = valid_scene(2_000_000_000);
        for j in 0..50 {
            let p = &mut s.lane_points[j];
            if j <= 25 {
                p.flags |= lane_flags::STOP_LINE;
            } else {
                p.lane_id = 3;
            }
        }
        s.lane_points[25].flags |= lane_flags::LANE_END;
        s.num_route = 2;
        s.route[1] = 3;
        let a = build(&s, Rules::V1);
        let b = build(&s, Rules::V2);
        let stop = |m: &ModelInput| {
            (0..m.num_route as usize)
                .filter(|&r| m.route_attr[r][4] == 1.0)
                .map(|r| m.route_xy[r])
                .collect::<Vec<_>>()
        };
        assert_eq!(stop(&a), vec![[60.0, 0.0]]);
        assert_eq!(stop(&b), vec![[60.0, 0.0]]);
        let xs: Vec<f32> = (0..b.num_route as usize)
            .map(|r| b.route_xy[r][0])
            .collect();
        let mut want: Vec<f32> = (0..9).map(|r| -8.0 + 8.0 * r as f32).collect(); // j 8..24
        want.push(60.0); // j = 25, the stop line
        want.extend((0..12).map(|r| 64.0 + 8.0 * r as f32)); // j = 26, 28, …, 48
        assert_eq!(xs, want);
        // Without the stop line the odd point is dropped like any other.
        s.lane_points[25].flags &= !lane_flags::STOP_LINE;
        let c = build(&s, Rules::V2);
        assert!((0..c.num_route as usize).all(|r| c.route_xy[r][0] != 60.0));
    }

    #[test]
    fn v2_route_has_at_most_32_points() {
        // One route lane of 121 points 2.5 m apart from x = -40; nearest j = 16 (x = 0).
        let mut s = valid_scene(2_000_000_000);
        let base = s.lane_points[0];
        for j in 0..121 {
            let p = &mut s.lane_points[j];
            *p = base;
            p.x = -40.0 + 2.5 * j as f32;
            p.flags = lane_flags::ROUTE | if j == 120 { lane_flags::LANE_END } else { 0 };
        }
        s.num_lane_points = 121;
        let (a, b) = (build(&s, Rules::V1), build(&s, Rules::V2));
        assert_eq!(a.num_route as usize, MODEL_ROUTE);
        assert_eq!(a.route_xy[0], [-5.0, 0.0]);
        assert_eq!(a.route_xy[MODEL_ROUTE - 1], [152.5, 0.0]);
        assert_eq!(b.num_route as usize, ROUTE_V2);
        assert_eq!(b.route_xy[0], [-5.0, 0.0]);
        assert_eq!(b.route_xy[ROUTE_V2 - 1], [150.0, 0.0]); // as far ahead as v1
        assert!(b.route_mask[ROUTE_V2..].iter().all(|&m| m == 0.0));
    }

    #[test]
    fn rules_names_round_trip() {
        for r in [Rules::V1, Rules::V2] {
            assert_eq!(r.name().parse::<Rules>().unwrap(), r);
            assert_eq!(serde_json::to_string(&r).unwrap(), format!("\"{r}\""));
        }
        assert!("v3".parse::<Rules>().is_err());
        assert_eq!(Rules::default(), Rules::V1);
    }
}
