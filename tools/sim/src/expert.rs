//! The rule-based expert: the ego's demonstration driver and the reference for progress.
//!
//! Each tick it builds a path along its route (with a smooth lateral blend when a lane change
//! is under way), finds what constrains it along that path (vehicles in the corridor, parked
//! cars, pedestrians about to cross, red lights, an occupied conflicting connector, the end of
//! a dropped lane) and rolls an IDM forward 8 s with jerk limits into a speed profile. It sees
//! the ground truth of the world, not the `SceneInput`.

use vigil_interfaces::{AgentKind, LaneKind, LightState};

use crate::agent::{AgentState, EgoShape, EgoState};
use crate::geom::{Polyline, V2, left, smoothstep, wrap};
use crate::road::RoadNetwork;
use crate::scenario::{Idm, ObstacleInit, Scenario};
use crate::tracker::PlanPoint;

/// Tuning of the expert.
#[derive(Debug, Clone, Copy)]
pub struct ExpertConfig {
    pub idm: Idm,
    /// Lateral acceleration it allows in curves, m/s².
    pub lat_accel: f64,
    /// Deceleration used to anticipate lower speed limits and curves, m/s².
    pub anticipate_decel: f64,
    /// Largest comfortable deceleration, m/s².
    pub max_decel: f64,
    /// Deceleration in an emergency, m/s².
    pub emergency_decel: f64,
    /// Jerk limits, m/s³ (rising, falling).
    pub jerk_up: f64,
    pub jerk_down: f64,
    /// Lane-change duration, seconds.
    pub lane_change_time: f64,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        Self {
            idm: Idm {
                a: 1.6,
                b: 2.0,
                t: 1.2,
                s0: 2.5,
            },
            lat_accel: 2.8,
            anticipate_decel: 1.4,
            max_decel: 3.8,
            emergency_decel: 7.0,
            jerk_up: 2.5,
            jerk_down: 3.5,
            lane_change_time: 4.5,
        }
    }
}

/// Speed past a crosswalk where a pedestrian waits at the kerb, m/s.
const CROSSWALK_CAUTION_SPEED: f64 = 5.0;

/// Largest deceleration a lane change may impose on the ego or its new follower, m/s².
const SAFE_DECEL: f64 = 1.2;

#[derive(Debug, Clone, Copy)]
struct LaneChange {
    /// Target lane and the arc length on it where the change started.
    target: u32,
    s_start: f64,
    d0: f64,
    length: f64,
}

/// What limits the speed at a place on the path.
#[derive(Debug, Clone, Copy)]
struct Constraint {
    /// Path arc length of the obstacle's near edge (for a stop point: where to stop the front).
    s: f64,
    v: f64,
    s0: f64,
}

/// A planned path and speed profile.
#[derive(Debug, Clone)]
pub struct ExpertPlan {
    pub points: Vec<PlanPoint>,
    pub path: Polyline,
}

/// The expert driver.
#[derive(Debug, Clone)]
pub struct Expert {
    pub cfg: ExpertConfig,
    route: Vec<u32>,
    cursor: usize,
    cur: u32,
    lc: Option<LaneChange>,
    /// Lane whose yellow light the expert decided to drive through.
    yellow_go: Option<u32>,
    shape: EgoShape,
}

struct PathBuild {
    path: Polyline,
    /// (lane, path arc length where the lane starts, where it ends).
    spans: Vec<(u32, f64, f64)>,
    s_ego: f64,
}

fn concat(net: &RoadNetwork, lanes: &[u32]) -> (Polyline, Vec<(u32, f64, f64)>) {
    let mut pts: Vec<V2> = vec![];
    let mut spans = vec![];
    let mut acc = 0.0;
    for &l in lanes {
        let path = &net.lane(l).path;
        let start = acc;
        for (k, p) in path.points().iter().enumerate() {
            if k == 0 && !pts.is_empty() {
                continue;
            }
            pts.push(*p);
        }
        acc += path.length();
        spans.push((l, start, acc));
    }
    (Polyline::new(pts), spans)
}

impl Expert {
    /// An expert for `scn` at the start of its log.
    pub fn new(scn: &Scenario, cfg: ExpertConfig) -> Self {
        Self {
            cfg,
            route: scn.route.clone(),
            cursor: 0,
            cur: scn.ego.lane,
            lc: None,
            yellow_go: None,
            shape: EgoShape {
                length: scn.ego.length,
                width: scn.ego.width,
                wheelbase: scn.ego.wheelbase,
            },
        }
    }

    /// The next lane after `l`: the successor on the route, else the first.
    fn next_lane(&self, net: &RoadNetwork, l: u32) -> Option<u32> {
        let succ = &net.lane(l).successors;
        succ.iter()
            .copied()
            .find(|s| self.route.contains(s))
            .or_else(|| succ.first().copied())
    }

    /// Keep `cur` on the lane the ego is driving.
    fn update_lane(&mut self, net: &RoadNetwork, p: V2) {
        for _ in 0..4 {
            let lane = net.lane(self.cur);
            let pr = lane.path.project(p);
            if pr.s <= lane.path.length() {
                break;
            }
            match self.next_lane(net, self.cur) {
                Some(n) => self.cur = n,
                None => break,
            }
        }
        if let Some(lc) = self.lc {
            let pr = net.lane(lc.target).path.project(p);
            let done = pr.s - lc.s_start >= lc.length
                || (self.cur != lc.target && !self.chain_contains(net, lc.target, self.cur));
            if done {
                self.lc = None;
            }
        }
    }

    fn chain_contains(&self, net: &RoadNetwork, from: u32, l: u32) -> bool {
        let mut x = from;
        for _ in 0..4 {
            if x == l {
                return true;
            }
            match self.next_lane(net, x) {
                Some(n) => x = n,
                None => return false,
            }
        }
        false
    }

    /// The route lane the ego should be on at its place (a neighbour of `cur` means a lane
    /// change is due).
    fn desired_lane(&mut self, net: &RoadNetwork) -> u32 {
        let cur = net.lane(self.cur);
        for idx in self.cursor..self.route.len().min(self.cursor + 8) {
            let r = self.route[idx];
            if r == self.cur {
                self.cursor = idx;
                return r;
            }
            if cur.left == Some(r) || cur.right == Some(r) {
                self.cursor = idx;
                return r;
            }
            for side in [cur.left, cur.right].into_iter().flatten() {
                let s = net.lane(side);
                if s.left == Some(r) || s.right == Some(r) {
                    return side;
                }
            }
        }
        self.cur
    }

    fn lane_chain(&self, net: &RoadNetwork, start: u32, min_len: f64, s_from: f64) -> Vec<u32> {
        let mut lanes = vec![start];
        let mut len = net.lane(start).path.length() - s_from;
        while len < min_len && lanes.len() < 32 {
            match self.next_lane(net, *lanes.last().unwrap()) {
                Some(n) => {
                    len += net.lane(n).path.length();
                    lanes.push(n);
                }
                None => break,
            }
        }
        lanes
    }

    /// Whether the target lane has a safe gap for the ego now.
    fn gap_ok(
        &self,
        net: &RoadNetwork,
        ego: &EgoState,
        target: u32,
        agents: &[AgentState],
    ) -> bool {
        let mut lanes: Vec<u32> = net
            .lane(target)
            .predecessors
            .first()
            .copied()
            .into_iter()
            .collect();
        lanes.extend(self.lane_chain(net, target, 80.0, 0.0));
        let (path, _) = concat(net, &lanes);
        let pe = path.project(ego.pos());
        let hw = net.lane(target).half_width;
        let hl = 0.5 * self.shape.length;
        for a in agents.iter().filter(|a| a.kind != AgentKind::Pedestrian) {
            if a.pos().distance(ego.pos()) > 90.0 {
                continue;
            }
            let pa = path.project(a.pos());
            if pa.lat.abs() > hw + 0.6 || pa.s < 0.0 || pa.s > path.length() {
                continue;
            }
            if wrap(a.yaw - path.heading_at(pa.s)).abs() > 1.0 {
                continue;
            }
            let ds = pa.s - pe.s;
            let ext = 0.5 * a.length;
            // MOBIL's safety criterion, with the IDM the expert itself drives by: neither the
            // ego behind its new leader nor the new follower behind the ego may need to brake
            // harder than `SAFE_DECEL`.
            let v0 = net.lane(target).speed_limit;
            if ds >= 0.0 {
                let gap = ds - ext - hl;
                if gap < 3.0 || self.cfg.idm.accel(ego.v, v0, gap, ego.v - a.v) < -SAFE_DECEL {
                    return false;
                }
            } else {
                let gap = -ds - ext - hl;
                let follower = Idm {
                    a: 1.5,
                    b: 2.0,
                    t: 1.4,
                    s0: 2.5,
                };
                if gap < 3.0 + 0.3 * a.v || follower.accel(a.v, v0, gap, a.v - ego.v) < -SAFE_DECEL
                {
                    return false;
                }
            }
        }
        true
    }

    fn build_path(&mut self, net: &RoadNetwork, ego: &EgoState) -> PathBuild {
        let horizon = (ego.v * 8.0 + 60.0).max(90.0);
        let base = self.lc.map_or(self.cur, |l| l.target);
        // Start one lane back so the path covers the ego's body even at a lane's start.
        let mut lanes: Vec<u32> = vec![];
        if let Some(&p) = net.lane(base).predecessors.first() {
            lanes.push(p);
        }
        let s_on = net.lane(base).path.project(ego.pos()).s.max(0.0);
        lanes.extend(self.lane_chain(net, base, horizon, s_on));
        let (raw, spans) = concat(net, &lanes);
        let pe = raw.project(ego.pos());
        let s0 = (pe.s - 10.0).max(0.0);
        // At the end of the map the path runs on straight (a stop constraint keeps the ego
        // from following it: see `plan`).
        let s1 = raw.length().max(pe.s + 30.0);
        let path = match self.lc {
            None => raw.slice(s0, s1, 1.0),
            Some(lc) => {
                let base_off = spans
                    .iter()
                    .find(|sp| sp.0 == lc.target)
                    .map_or(0.0, |sp| sp.1);
                let n = ((s1 - s0) / 1.0).ceil().max(2.0) as usize;
                let pts = (0..=n)
                    .map(|k| {
                        let s = s0 + (s1 - s0) * k as f64 / n as f64;
                        let u = (s - base_off - lc.s_start) / lc.length;
                        let d = lc.d0 * (1.0 - smoothstep(u));
                        raw.point_at(s) + left(raw.heading_at(s)) * d
                    })
                    .collect();
                Polyline::new(pts)
            }
        };
        let spans = spans
            .into_iter()
            .map(|(l, a, b)| (l, a - s0, b - s0))
            .collect();
        let s_ego = path.project(ego.pos()).s;
        PathBuild { path, spans, s_ego }
    }

    /// Plan from the ego's state: pick the lane (maybe start a lane change), build the path,
    /// collect what the ego must stop or slow for along it, and roll IDM out over 8 s.
    pub fn plan(
        &mut self,
        net: &RoadNetwork,
        t: f64,
        ego: &EgoState,
        agents: &[AgentState],
        obstacles: &[ObstacleInit],
    ) -> ExpertPlan {
        self.update_lane(net, ego.pos());
        self.maybe_change_lane(net, ego, agents);
        let pending_change = self.lc.is_none() && self.desired_lane(net) != self.cur;
        let pb = self.build_path(net, ego);
        let view = PathView {
            net,
            path: &pb.path,
            s_e: pb.s_ego,
            hl: 0.5 * self.shape.length,
            hw: 0.5 * self.shape.width,
        };
        let on_conn = view.connectors_of(agents);
        let mut cons: Vec<Constraint> = vec![];
        // Speed caps `(path arc length, speed)`: crosswalks with someone waiting at the kerb.
        let mut caps: Vec<(f64, f64)> = vec![];
        self.agent_constraints(&view, ego, agents, &on_conn, &mut cons);
        view.obstacle_constraints(ego, obstacles, &mut cons);
        self.route_constraints(
            &view,
            &pb.spans,
            t,
            ego,
            agents,
            &on_conn,
            pending_change,
            &mut cons,
            &mut caps,
        );
        let vmax = self.speed_profile(&view, &pb.spans, &caps);
        let points = self.rollout(&view, ego, &cons, &vmax);
        ExpertPlan {
            points,
            path: pb.path,
        }
    }

    /// Start a lane change towards the desired lane when there is a gap.
    fn maybe_change_lane(&mut self, net: &RoadNetwork, ego: &EgoState, agents: &[AgentState]) {
        if self.lc.is_some() {
            return;
        }
        let p = ego.pos();
        let want = self.desired_lane(net);
        if want != self.cur && self.gap_ok(net, ego, want, agents) {
            let tl = net.lane(want);
            let pr = tl.path.project(p);
            let left_here = net.lane(self.cur).path.length() - net.lane(self.cur).path.project(p).s;
            let dead_end = net.lane(self.cur).successors.is_empty();
            let mut length = (ego.v * self.cfg.lane_change_time).clamp(20.0, 70.0);
            if dead_end {
                length = length.min((left_here + 4.0).max(12.0));
            }
            self.lc = Some(LaneChange {
                target: want,
                s_start: pr.s,
                d0: pr.lat,
                length,
            });
            self.cur = want;
        }
    }

    /// Pedestrians near the path, vehicles in the corridor, crossing traffic in intersections.
    fn agent_constraints(
        &self,
        view: &PathView<'_>,
        ego: &EgoState,
        agents: &[AgentState],
        on_conn: &[Option<u32>],
        cons: &mut Vec<Constraint>,
    ) {
        let (path, s_e, hl, hw) = (view.path, view.s_e, view.hl, view.hw);
        let p = ego.pos();
        for (ai, a) in agents.iter().enumerate() {
            if a.pos().distance(p) > path.length() + 10.0 {
                continue;
            }
            if a.kind == AgentKind::Pedestrian {
                let vel = a.vel();
                for k in 0..=6 {
                    let q = a.pos() + vel * (0.5 * k as f64);
                    let pr = path.project(q);
                    if pr.s > s_e + hl - 1.0 && pr.s < path.length() && pr.lat.abs() < hw + 1.6 {
                        cons.push(Constraint {
                            s: pr.s - 1.0,
                            v: 0.0,
                            s0: 2.5,
                        });
                        break;
                    }
                }
                continue;
            }
            if let Some(pr) = view.corridor(a.pos(), a.width) {
                let dh = wrap(a.yaw - path.heading_at(pr.s));
                let ext = 0.5 * a.length * dh.cos().abs() + 0.5 * a.width * dh.sin().abs();
                cons.push(Constraint {
                    s: pr.s - ext,
                    v: (a.v * dh.cos()).max(0.0),
                    s0: self.cfg.idm.s0,
                });
                continue;
            }
            // Crossing traffic inside the intersection: where its straight-line motion meets
            // the path, if the ego would get there at about the same time.
            if a.v > 0.5 && (view.in_box(a.pos()) || on_conn[ai].is_some()) {
                let vel = a.vel();
                for k in 1..=6 {
                    let dt = 0.5 * k as f64;
                    let q = a.pos() + vel * dt;
                    let pr = path.project(q);
                    if pr.s > s_e + hl
                        && pr.s < path.length()
                        && pr.lat.abs() < hw + 0.5 * a.width + 0.5
                    {
                        let dh = wrap(a.yaw - path.heading_at(pr.s));
                        if dh.cos() > 0.8 {
                            break; // it drives along the path: a leader soon, not a crossing
                        }
                        let t_ego = (pr.s - s_e - hl) / ego.v.max(1.0);
                        if (t_ego - dt).abs() < 2.5 {
                            cons.push(Constraint {
                                s: pr.s - 0.5 * a.length - 1.0,
                                v: 0.0,
                                s0: 2.0,
                            });
                        }
                        break;
                    }
                }
            }
        }
    }

    /// Lights, connector conflicts, crosswalks and dead ends along the path's lanes.
    #[allow(clippy::too_many_arguments)]
    fn route_constraints(
        &mut self,
        view: &PathView<'_>,
        spans: &[(u32, f64, f64)],
        t: f64,
        ego: &EgoState,
        agents: &[AgentState],
        on_conn: &[Option<u32>],
        pending_change: bool,
        cons: &mut Vec<Constraint>,
        caps: &mut Vec<(f64, f64)>,
    ) {
        let (net, path, s_e, hl, hw) = (view.net, view.path, view.s_e, view.hl, view.hw);
        for (k, &(l, a, b)) in spans.iter().enumerate() {
            let lane = net.lane(l);
            if b < s_e - 1.0 || a > path.length() {
                continue;
            }
            if lane.stop_line
                && let Some(li) = lane.light
            {
                let state = net.lights[li].state(t);
                let gap = b - (s_e + hl);
                let stop = match state {
                    LightState::Red => gap > -0.5,
                    LightState::Yellow => {
                        if self.yellow_go != Some(l) && ego.v * ego.v / (2.0 * gap.max(0.1)) > 3.0 {
                            self.yellow_go = Some(l);
                        }
                        self.yellow_go != Some(l) && gap > -0.5
                    }
                    _ => false,
                };
                if stop {
                    cons.push(Constraint {
                        s: b,
                        v: 0.0,
                        s0: 0.8,
                    });
                }
            }
            if lane.kind == LaneKind::Connector && a > s_e + hl - 0.5 && a < s_e + 40.0 {
                let busy = on_conn.iter().flatten().any(|&c| net.conflict(c, l));
                if busy {
                    cons.push(Constraint {
                        s: a,
                        v: 0.0,
                        s0: 0.8,
                    });
                }
            }
            // Yield to pedestrians on (or stepping onto) a crosswalk the path crosses.
            for &(cw, sc) in &lane.crossings {
                let s_cross = a + sc;
                let cwk = &net.crosswalks[cw];
                if s_cross - cwk.half_width < s_e + hl - 0.5 || s_cross > path.length() {
                    continue;
                }
                let h = path.heading_at(s_cross);
                let gap = s_cross - cwk.half_width - (s_e + hl);
                for ped in agents.iter().filter(|p| p.kind == AgentKind::Pedestrian) {
                    let pc = cwk.path.project(ped.pos());
                    if pc.lat.abs() > cwk.half_width + 1.0
                        || pc.s < -3.0
                        || pc.s > cwk.path.length() + 3.0
                    {
                        continue;
                    }
                    let lat = path.project(ped.pos()).lat;
                    let v_lat = ped.vel().dot(left(h));
                    let near = lat.abs() < hw + 1.8;
                    let approaching = ped.v > 0.2 && lat * v_lat < 0.0 && lat.abs() < 15.0;
                    // Too late to stop comfortably (short of the standstill gap) for someone
                    // not yet at the lane: go; they are still metres away when the ego passes.
                    let late = !near && ego.v * ego.v / (2.0 * (gap - 1.5).max(0.1)) > 2.0;
                    if ped.v <= 0.2 && lat.abs() < 15.0 {
                        caps.push((s_cross - cwk.half_width, CROSSWALK_CAUTION_SPEED));
                    }
                    if (near || approaching) && !late {
                        cons.push(Constraint {
                            s: s_cross - cwk.half_width,
                            v: 0.0,
                            s0: 1.5,
                        });
                        break;
                    }
                }
            }
            let last = k + 1 == spans.len();
            if last && lane.successors.is_empty() {
                // A dropped lane (wait to merge) or the end of the map.
                let margin = if pending_change { 8.0 } else { 1.0 };
                cons.push(Constraint {
                    s: b - margin,
                    v: 0.0,
                    s0: 0.5,
                });
            }
        }
    }

    /// Speed allowed at each metre of the path: limits and curvature, the caps, anticipated
    /// backwards at the anticipation deceleration.
    fn speed_profile(
        &self,
        view: &PathView<'_>,
        spans: &[(u32, f64, f64)],
        caps: &[(f64, f64)],
    ) -> Vec<f64> {
        let path = view.path;
        let n = path.length().ceil() as usize + 1;
        let mut vmax = vec![0.0; n];
        for (i, vm) in vmax.iter_mut().enumerate() {
            let s = i as f64;
            let limit = spans
                .iter()
                .find(|sp| s >= sp.1 && s <= sp.2)
                .map_or(30.0, |sp| view.net.lane(sp.0).speed_limit);
            let k = path.curvature_at(s).abs().max(1e-4);
            *vm = limit.min((self.cfg.lat_accel / k).sqrt());
        }
        for &(s_cap, v_cap) in caps {
            let lo = (s_cap - 6.0).max(0.0) as usize;
            let hi = ((s_cap + 6.0).max(0.0) as usize).min(n - 1);
            for vm in &mut vmax[lo..=hi] {
                *vm = vm.min(v_cap);
            }
        }
        for i in (0..n - 1).rev() {
            let lim = (vmax[i + 1] * vmax[i + 1] + 2.0 * self.cfg.anticipate_decel).sqrt();
            vmax[i] = vmax[i].min(lim);
        }
        vmax
    }

    /// IDM along the path under every constraint, jerk- and deceleration-limited, 81 points at
    /// 0.1 s.
    fn rollout(
        &self,
        view: &PathView<'_>,
        ego: &EgoState,
        cons: &[Constraint],
        vmax: &[f64],
    ) -> Vec<PlanPoint> {
        let (path, hl) = (view.path, view.hl);
        let n = vmax.len();
        let v_allow = |s: f64| vmax[(s.max(0.0) as usize).min(n - 1)];
        let dt = 0.1;
        let mut pts = Vec::with_capacity(81);
        let (mut s, mut v, mut a_prev) = (view.s_e, ego.v, ego.a);
        for k in 0..=80 {
            let tk = k as f64 * dt;
            let v0 = v_allow(s + hl).max(0.3);
            let mut a = self.cfg.idm.accel(v, v0, f64::INFINITY, 0.0);
            for c in cons {
                let lead_s = c.s + c.v * tk;
                let gap = lead_s - s - hl;
                let mut idm = self.cfg.idm;
                idm.s0 = c.s0;
                a = a.min(idm.accel(v, v0, gap, v - c.v));
            }
            let urgent = a < -self.cfg.max_decel;
            let floor = if urgent {
                -self.cfg.emergency_decel
            } else {
                -self.cfg.max_decel
            };
            let jd = if a < -2.5 {
                3.0 * self.cfg.jerk_down
            } else {
                self.cfg.jerk_down
            };
            let mut a = a.clamp(floor, self.cfg.idm.a);
            a = a.clamp(a_prev - jd * dt, a_prev + self.cfg.jerk_up * dt);
            if v + a * dt < 0.0 {
                a = -v / dt;
            }
            if v < 0.05 && a < 0.0 {
                a = 0.0;
                v = 0.0;
            }
            let pos = path.point_at(s);
            pts.push(PlanPoint {
                t: tk,
                x: pos.x,
                y: pos.y,
                yaw: path.heading_at(s),
                v,
                a,
                kappa: path.curvature_at(s),
            });
            s += v * dt + 0.5 * a * dt * dt;
            v = (v + a * dt).max(0.0);
            a_prev = a;
        }
        pts
    }
}

/// The ego's path for one plan, and the ego's place and size on it.
struct PathView<'a> {
    net: &'a RoadNetwork,
    path: &'a Polyline,
    /// The ego's arc length on the path.
    s_e: f64,
    /// Half the ego's length and width.
    hl: f64,
    hw: f64,
}

impl PathView<'_> {
    /// The projection of `p` when a road user of width `w` there is in the ego's corridor
    /// ahead.
    fn corridor(&self, p: V2, w: f64) -> Option<crate::geom::Proj> {
        let pr = self.path.project(p);
        (pr.s > self.s_e && pr.s < self.path.length() && pr.lat.abs() < self.hw + 0.5 * w + 0.45)
            .then_some(pr)
    }

    /// Whether `p` is inside an intersection box.
    fn in_box(&self, p: V2) -> bool {
        self.net.areas.iter().any(|a| a.contains(p))
    }

    /// The connector each moving vehicle inside an intersection is on (located once).
    fn connectors_of(&self, agents: &[AgentState]) -> Vec<Option<u32>> {
        let net = self.net;
        agents
            .iter()
            .map(|o| {
                if o.kind == AgentKind::Pedestrian || o.v <= 0.2 || !self.in_box(o.pos()) {
                    return None;
                }
                net.locate(o.pos(), o.yaw)
                    .map(|l| l.lane)
                    .filter(|&l| net.lane(l).kind == LaneKind::Connector)
            })
            .collect()
    }

    /// Parked cars in the corridor.
    fn obstacle_constraints(
        &self,
        ego: &EgoState,
        obstacles: &[ObstacleInit],
        cons: &mut Vec<Constraint>,
    ) {
        for o in obstacles {
            if o.bbox.c.distance(ego.pos()) > self.path.length() + 10.0 {
                continue;
            }
            if let Some(pr) = self.corridor(o.bbox.c, 2.0 * o.bbox.hw) {
                cons.push(Constraint {
                    s: pr.s - o.bbox.hl,
                    v: 0.0,
                    s0: 2.5,
                });
            }
        }
    }
}
