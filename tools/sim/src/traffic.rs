//! Surrounding traffic: vehicles driven by the Intelligent Driver Model along lane plans with
//! MOBIL lane changes, traffic-light and crosswalk compliance and intersection yielding;
//! pedestrians walking crosswalks. This produces the scenario's log together with the expert.

use vigil_interfaces::{AgentKind, LaneKind, LightState};

use crate::agent::{AgentState, EgoShape, EgoState};
use crate::geom::{V2, left, smoothstep, wrap};
use crate::rng::Pcg32;
use crate::road::RoadNetwork;
use crate::scenario::{Idm, PedInit, Scenario, Spawn, extend};

/// Deceleration a vehicle accepts to stop for a yellow light, m/s².
pub const YELLOW_DECEL: f64 = 3.0;
/// How far ahead vehicles look for leaders, metres.
const LOOKAHEAD: f64 = 120.0;
/// Comfortable lateral acceleration in curves, m/s².
const LAT_ACCEL: f64 = 2.5;

#[derive(Debug, Clone)]
struct LaneChange {
    from: u32,
    lat0: f64,
    progress: f64,
    duration: f64,
}

/// A vehicle driven by IDM along its lane plan.
#[derive(Debug, Clone)]
pub struct Vehicle {
    pub id: u32,
    pub kind: AgentKind,
    pub length: f64,
    pub width: f64,
    plan: Vec<u32>,
    idx: usize,
    s: f64,
    pub v: f64,
    pub a: f64,
    v_des: f64,
    idm: Idm,
    hold_until: Option<f64>,
    mobil: bool,
    lc: Option<LaneChange>,
    lc_cooldown: f64,
    /// Decided to go through the current yellow.
    yellow_go: bool,
}

impl Vehicle {
    fn lane(&self) -> u32 {
        self.plan[self.idx]
    }
    fn lat(&self) -> f64 {
        self.lc
            .as_ref()
            .map_or(0.0, |l| l.lat0 * (1.0 - smoothstep(l.progress)))
    }
    fn lat_rate(&self) -> f64 {
        self.lc.as_ref().map_or(0.0, |l| {
            let p = l.progress.clamp(0.0, 1.0);
            -l.lat0 * 6.0 * p * (1.0 - p) / l.duration
        })
    }
    /// Position and heading.
    pub fn pose(&self, net: &RoadNetwork) -> (V2, f64) {
        let lane = net.lane(self.lane());
        let h = lane.path.heading_at(self.s);
        let p = lane.path.point_at(self.s) + left(h) * self.lat();
        let dh = if self.v > 0.5 {
            (self.lat_rate() / self.v).atan()
        } else {
            0.0
        };
        (p, wrap(h + dh))
    }
}

/// A pedestrian walking a crosswalk.
#[derive(Debug, Clone)]
pub struct Pedestrian {
    pub init: PedInit,
    walked: f64,
    pub done: bool,
    /// Waiting because a vehicle stands in the way.
    blocked: bool,
}

/// The ego as the traffic sees it.
#[derive(Debug, Clone)]
pub struct EgoView {
    pub state: EgoState,
    pub shape: EgoShape,
}

/// Occupant of a lane: (vehicle index or usize::MAX for the ego, s, half length, speed).
#[derive(Debug, Clone, Copy)]
struct Occ {
    who: usize,
    s: f64,
    hl: f64,
    v: f64,
}

/// All traffic of a scenario.
#[derive(Debug, Clone)]
pub struct Traffic {
    pub vehicles: Vec<Vehicle>,
    pub peds: Vec<Pedestrian>,
    spawns: Vec<Spawn>,
    rng: Pcg32,
    next_id: u32,
}

const EGO: usize = usize::MAX;

impl Traffic {
    /// The traffic of `scn` at the start of its log.
    pub fn new(scn: &Scenario) -> Self {
        let vehicles: Vec<Vehicle> = scn
            .vehicles
            .iter()
            .map(|v| Vehicle {
                id: v.id,
                kind: v.kind,
                length: v.length,
                width: v.width,
                plan: v.plan.clone(),
                idx: 0,
                s: v.s,
                v: v.v,
                a: 0.0,
                v_des: v.v_des,
                idm: v.idm,
                hold_until: v.hold_until,
                mobil: v.mobil,
                lc: None,
                lc_cooldown: 3.0,
                yellow_go: false,
            })
            .collect();
        let next_id = vehicles.iter().map(|v| v.id).max().unwrap_or(0).max(100) + 1;
        Self {
            vehicles,
            peds: scn
                .pedestrians
                .iter()
                .map(|p| Pedestrian {
                    init: p.clone(),
                    walked: 0.0,
                    done: false,
                    blocked: false,
                })
                .collect(),
            spawns: scn.spawns.clone(),
            rng: Pcg32::new(scn.seed as u64 ^ 0x5eed, 99),
            next_id,
        }
    }

    /// Current states of every vehicle and pedestrian, in id order of creation.
    pub fn states(&self, net: &RoadNetwork, t: f64) -> Vec<AgentState> {
        let mut out = Vec::with_capacity(self.vehicles.len() + self.peds.len());
        for v in &self.vehicles {
            let (p, yaw) = v.pose(net);
            out.push(AgentState {
                id: v.id,
                kind: v.kind,
                x: p.x,
                y: p.y,
                yaw,
                v: v.v,
                length: v.length,
                width: v.width,
            });
        }
        for p in &self.peds {
            if let Some(s) = ped_state(net, p, t) {
                out.push(s);
            }
        }
        out
    }

    fn occupancy(&self, net: &RoadNetwork, ego: Option<&EgoView>) -> Vec<Vec<Occ>> {
        let mut occ = vec![Vec::new(); net.lanes.len()];
        for (i, v) in self.vehicles.iter().enumerate() {
            occ[v.lane() as usize].push(Occ {
                who: i,
                s: v.s,
                hl: 0.5 * v.length,
                v: v.v,
            });
            // Just past a fork its body still covers the sibling connectors' starts.
            let lane = net.lane(v.lane());
            if lane.kind == LaneKind::Connector && v.s - 0.5 * v.length < 8.0 {
                for &p in &lane.predecessors {
                    for &sib in &net.lane(p).successors {
                        if sib != v.lane() {
                            occ[sib as usize].push(Occ {
                                who: i,
                                s: v.s,
                                hl: 0.5 * v.length,
                                v: v.v,
                            });
                        }
                    }
                }
            }
            if let Some(lc) = &v.lc
                && v.lat().abs() > 0.8
            {
                let (p, _) = v.pose(net);
                let s = net.lane(lc.from).path.project(p).s;
                occ[lc.from as usize].push(Occ {
                    who: i,
                    s,
                    hl: 0.5 * v.length,
                    v: v.v,
                });
            }
        }
        if let Some(e) = ego {
            let c = e.state.pos();
            let f = c + crate::geom::dir(e.state.yaw) * (0.5 * e.shape.length);
            let hw = 0.5 * e.shape.width;
            let probes = [c, f + left(e.state.yaw) * hw, f - left(e.state.yaw) * hw];
            let mut seen: Vec<u32> = vec![];
            for p in probes {
                for (lane, _, _) in net.lanes_at(p, 0.0) {
                    let l = net.lane(lane);
                    let pr = l.path.project(c);
                    if wrap(l.path.heading_at(pr.s) - e.state.yaw).abs() < 1.2
                        && !seen.contains(&lane)
                    {
                        seen.push(lane);
                        occ[lane as usize].push(Occ {
                            who: EGO,
                            s: pr.s,
                            hl: 0.5 * e.shape.length,
                            v: e.state.v,
                        });
                    }
                }
            }
        }
        occ
    }

    /// Advance by `dt` from scenario time `t`.
    pub fn step(
        &mut self,
        net: &RoadNetwork,
        t: f64,
        dt: f64,
        ego: Option<&EgoView>,
        agents_now: &[AgentState],
    ) {
        let occ = self.occupancy(net, ego);
        let peds: Vec<AgentState> = agents_now
            .iter()
            .filter(|a| a.kind == AgentKind::Pedestrian)
            .copied()
            .collect();
        let n = self.vehicles.len();
        let mut accels = vec![0.0; n];
        for (i, acc) in accels.iter_mut().enumerate() {
            *acc = self.accel(net, i, t, &occ, &peds);
        }
        // Lane changes (MOBIL), staggered so not everyone decides in the same tick.
        let tick = (t / dt).round() as i64;
        for i in 0..n {
            let v = &self.vehicles[i];
            if v.lc.is_none()
                && (tick + v.id as i64) % 10 == 0
                && v.lc_cooldown <= 0.0
                && let Some((target, s)) = self.mobil(net, i, t, &occ, &peds)
            {
                let (p, _) = self.vehicles[i].pose(net);
                let tl = net.lane(target);
                let pr = tl.path.project(p);
                let veh = &mut self.vehicles[i];
                let from = veh.lane();
                veh.plan = extend(net, vec![target], None);
                veh.idx = 0;
                veh.s = s.max(0.0).min(tl.path.length());
                // Slower vehicles take longer, so the heading stays plausible.
                let duration = (14.0 / veh.v.max(1.0)).clamp(4.0, 10.0);
                veh.lc = Some(LaneChange {
                    from,
                    lat0: pr.lat,
                    progress: 0.0,
                    duration,
                });
                veh.lc_cooldown = 6.0;
            }
        }
        for (i, veh) in self.vehicles.iter_mut().enumerate() {
            veh.lc_cooldown -= dt;
            if veh.hold_until.is_some_and(|h| t < h) {
                veh.v = 0.0;
                veh.a = 0.0;
                continue;
            }
            let a = accels[i];
            let v0 = veh.v;
            let v1 = (v0 + a * dt).max(0.0);
            let ds = if v0 + a * dt < 0.0 {
                if a < 0.0 { v0 * v0 / (-2.0 * a) } else { 0.0 }
            } else {
                v0 * dt + 0.5 * a * dt * dt
            };
            veh.v = v1;
            veh.a = a;
            veh.s += ds.max(0.0);
            if let Some(lc) = &mut veh.lc {
                lc.progress += dt / lc.duration;
                if lc.progress >= 1.0 {
                    veh.lc = None;
                }
            }
            loop {
                let len = net.lane(veh.lane()).path.length();
                if veh.s <= len {
                    break;
                }
                if veh.idx + 1 < veh.plan.len() {
                    veh.s -= len;
                    veh.idx += 1;
                    veh.yellow_go = false;
                } else {
                    veh.v = -1.0; // marks "left the map"
                    break;
                }
            }
        }
        self.vehicles.retain(|v| v.v >= 0.0);
        let ego_box = ego.map(|e| e.shape.bbox(&e.state));
        for p in &mut self.peds {
            let t1 = t + dt;
            // Pedestrians do not walk into vehicles: wait while one stands in the way.
            p.blocked = false;
            if t1 > p.init.start_t
                && let Some(me) = agents_now.iter().find(|a| a.id == p.init.id)
            {
                let ahead = me.pos() + crate::geom::dir(me.yaw) * 1.2;
                let in_way =
                    |b: &crate::geom::Obb| b.distance(ahead) < 0.9 || b.distance(me.pos()) < 0.5;
                p.blocked = ego_box.as_ref().is_some_and(in_way)
                    || agents_now
                        .iter()
                        .any(|a| a.kind != AgentKind::Pedestrian && in_way(&a.bbox()));
            }
            if t1 > p.init.start_t && !p.blocked {
                p.walked += p.init.speed * dt.min(t1 - p.init.start_t);
            }
            if p.walked > net.crosswalks[p.init.crosswalk].path.length() + 3.0 {
                p.done = true;
            }
        }
        self.peds.retain(|p| !p.done);
        self.spawn(net, dt, &occ);
    }

    fn spawn(&mut self, net: &RoadNetwork, dt: f64, occ: &[Vec<Occ>]) {
        for k in 0..self.spawns.len() {
            let sp = self.spawns[k].clone();
            if !self.rng.chance(sp.rate * dt) {
                continue;
            }
            if occ[sp.lane as usize].iter().any(|o| o.s < 25.0) {
                continue;
            }
            let plan = extend(net, vec![sp.lane], Some(&mut self.rng));
            let id = self.next_id;
            self.next_id += 1;
            let (length, width) = (self.rng.range(4.2, 5.1), self.rng.range(1.75, 2.0));
            let limit = net.lane(sp.lane).speed_limit;
            self.vehicles.push(Vehicle {
                id,
                kind: AgentKind::Vehicle,
                length,
                width,
                plan,
                idx: 0,
                s: 0.5 * length,
                v: sp.v,
                a: 0.0,
                v_des: limit * self.rng.range(0.75, 0.95),
                idm: Idm {
                    a: self.rng.range(1.2, 1.8),
                    b: 2.0,
                    t: self.rng.range(1.1, 1.6),
                    s0: 2.0,
                },
                hold_until: None,
                mobil: false,
                lc: None,
                lc_cooldown: 5.0,
                yellow_go: false,
            });
        }
    }

    /// Desired speed at the vehicle's place, lowered ahead of curves.
    fn desired_speed(&self, net: &RoadNetwork, i: usize) -> f64 {
        let v = &self.vehicles[i];
        let mut v0 = v.v_des.min(net.lane(v.lane()).speed_limit);
        let mut dist = -v.s;
        for &l in &v.plan[v.idx..] {
            let lane = net.lane(l);
            let len = lane.path.length();
            let mut s = (v.s + 2.0).max(0.0);
            if dist > -v.s {
                s = 0.0;
            }
            while s < len {
                let d = dist + s;
                if d > 40.0 {
                    return v0;
                }
                let k = lane.path.curvature_at(s).abs();
                if k > 1e-3 {
                    let vc = (LAT_ACCEL / k).sqrt();
                    v0 = v0.min((vc * vc + 2.0 * 1.5 * d.max(0.0)).sqrt());
                }
                s += 3.0;
            }
            dist += len;
        }
        v0
    }

    fn accel(
        &self,
        net: &RoadNetwork,
        i: usize,
        t: f64,
        occ: &[Vec<Occ>],
        peds: &[AgentState],
    ) -> f64 {
        let v = &self.vehicles[i];
        let v0 = self.desired_speed(net, i);
        let hl = 0.5 * v.length;
        let mut a = v.idm.accel(v.v, v0, f64::INFINITY, 0.0);
        let mut consider = |gap: f64, v_lead: f64, s0: Option<f64>| {
            let mut idm = v.idm;
            if let Some(s0) = s0 {
                idm.s0 = s0;
            }
            a = a.min(idm.accel(v.v, v0, gap, v.v - v_lead));
        };
        let mut lanes: Vec<(u32, f64)> = vec![]; // (lane, distance from the vehicle to its start)
        let mut dist = -v.s;
        for &l in &v.plan[v.idx..] {
            lanes.push((l, dist));
            dist += net.lane(l).path.length();
            if dist > LOOKAHEAD {
                break;
            }
        }
        if let Some(lc) = &v.lc
            && v.lat().abs() > 0.8
        {
            let (p, _) = v.pose(net);
            let s = net.lane(lc.from).path.project(p).s;
            lanes.push((lc.from, -s));
        }
        // Leaders.
        for &(l, d0) in &lanes {
            for o in &occ[l as usize] {
                if o.who == i {
                    continue;
                }
                let ahead = d0 + o.s;
                if ahead <= 0.0 {
                    continue;
                }
                consider(ahead - o.hl - hl, o.v, None);
            }
        }
        let last_lane = *v.plan.last().unwrap();
        for (k, &(l, d0)) in lanes.iter().enumerate() {
            let lane = net.lane(l);
            let end = d0 + lane.path.length();
            // Traffic lights.
            if lane.stop_line
                && end > hl - 0.5
                && let Some(li) = lane.light
            {
                let state = net.lights[li].state(t);
                let gap = end - hl - 0.5;
                let stop = match state {
                    LightState::Red => gap > -0.5,
                    LightState::Yellow => {
                        !v.yellow_go && v.v * v.v / (2.0 * gap.max(0.1)) < YELLOW_DECEL
                    }
                    _ => false,
                };
                if stop {
                    consider(gap.max(0.0), 0.0, Some(0.5));
                }
            }
            // Crosswalks.
            for &(cw, sc) in &lane.crossings {
                let stop_at = d0 + sc - net.crosswalks[cw].half_width - 1.5;
                if stop_at - hl < 0.0 {
                    continue;
                }
                if peds.iter().any(|p| ped_conflict(net, l, sc, p)) {
                    consider(stop_at - hl, 0.0, Some(0.5));
                }
            }
            // Yield at intersections: a conflicting connector is occupied.
            if lane.kind == LaneKind::Connector && d0 > 0.0 && d0 < 30.0 {
                let busy = self.vehicles.iter().enumerate().any(|(j, o)| {
                    j != i
                        && net.lane(o.lane()).kind == LaneKind::Connector
                        && net.conflict(o.lane(), l)
                });
                if busy {
                    consider(d0 - hl - 0.5, 0.0, Some(0.5));
                }
            }
            // Dead end with the map going on (a lane drop): stop and wait to merge.
            if l == last_lane
                && k + 1 == lanes.len()
                && lane.successors.is_empty()
                && lane.left.is_some()
            {
                consider(end - hl - 1.0, 0.0, Some(0.5));
            }
        }
        a.clamp(-7.0, v.idm.a)
    }

    /// A lane change that MOBIL accepts: (target lane, arc length on it).
    fn mobil(
        &self,
        net: &RoadNetwork,
        i: usize,
        t: f64,
        occ: &[Vec<Occ>],
        peds: &[AgentState],
    ) -> Option<(u32, f64)> {
        let v = &self.vehicles[i];
        let lane = net.lane(v.lane());
        if lane.kind != LaneKind::Lane || v.hold_until.is_some() {
            return None;
        }
        let must =
            lane.successors.is_empty() && lane.left.is_some() && lane.path.length() - v.s < 150.0;
        if (!v.mobil || v.v < 5.0) && !must {
            return None;
        }
        let a_now = self.accel(net, i, t, occ, peds);
        let (p, _) = v.pose(net);
        let mut best: Option<(f64, u32, f64)> = None;
        for (target, bias) in [(lane.left, 0.0), (lane.right, 0.15)] {
            let Some(target) = target else { continue };
            if net.lane(target).stop_line
                || (lane.successors.is_empty() != net.lane(target).successors.is_empty() && !must)
            {
                continue;
            }
            let tl = net.lane(target);
            let s = tl.path.project(p).s;
            // Leader and follower on the target lane (and its neighbours along the chain).
            let chain_fwd = extend(net, vec![target], None);
            let mut lead: Option<(f64, f64)> = None; // (gap, v)
            let mut dist = -s;
            for &l in &chain_fwd {
                for o in &occ[l as usize] {
                    let ahead = dist + o.s;
                    if ahead > -(o.hl + 0.5 * v.length) && o.who != i {
                        let gap = ahead - o.hl - 0.5 * v.length;
                        if lead.is_none_or(|x| gap < x.0) {
                            lead = Some((gap, o.v));
                        }
                    }
                }
                dist += net.lane(l).path.length();
                if dist > 80.0 {
                    break;
                }
            }
            let mut follow: Option<(f64, f64, usize)> = None;
            let mut back_lanes = vec![(target, 0.0)];
            if let Some(&p0) = tl.predecessors.first() {
                back_lanes.push((p0, net.lane(p0).path.length()));
            }
            for (l, off) in back_lanes {
                for o in &occ[l as usize] {
                    let behind = s + off - o.s;
                    if behind >= o.hl + 0.5 * v.length - 1e-9 && o.who != i {
                        let gap = behind - o.hl - 0.5 * v.length;
                        if follow.is_none_or(|x| gap < x.0) {
                            follow = Some((gap, o.v, o.who));
                        }
                    }
                }
            }
            if lead.is_some_and(|l| l.0 < 2.0) || follow.is_some_and(|f| f.0 < 2.0) {
                continue;
            }
            let v0 = self.desired_speed(net, i);
            let a_new = match lead {
                Some((g, vl)) => v.idm.accel(v.v, v0, g, v.v - vl),
                None => v.idm.accel(v.v, v0, f64::INFINITY, 0.0),
            };
            let mut follower_loss = 0.0;
            if let Some((g, vf, who)) = follow {
                let (idm, v0f) = if who == EGO {
                    (
                        Idm {
                            a: 1.5,
                            b: 2.0,
                            t: 1.3,
                            s0: 2.5,
                        },
                        vf.max(5.0),
                    )
                } else {
                    (self.vehicles[who].idm, self.vehicles[who].v_des)
                };
                let af_new = idm.accel(vf, v0f, g, vf - v.v);
                // Never make the follower (the ego in particular) brake hard.
                if af_new < -1.5 || (who == EGO && g < vf * 1.2 + 4.0) {
                    continue;
                }
                follower_loss = (idm.accel(vf, v0f, f64::INFINITY, 0.0) - af_new).max(0.0);
            }
            let gain = a_new - a_now - 0.3 * follower_loss + bias + if must { 3.0 } else { 0.0 };
            if gain > 0.4 && best.as_ref().is_none_or(|b| gain > b.0) {
                best = Some((gain, target, s));
            }
        }
        best.map(|b| (b.1, b.2))
    }
}

/// Whether pedestrian `p` is on, or about to step onto, lane `lane` around arc length `sc`.
pub fn ped_conflict(net: &RoadNetwork, lane: u32, sc: f64, p: &AgentState) -> bool {
    let l = net.lane(lane);
    let pos = p.pos();
    if pos.distance(l.path.point_at(sc)) > 25.0 {
        return false;
    }
    let vel = p.vel();
    [0.0, 0.7, 1.4, 2.1].iter().any(|&dt| {
        let q = pos + vel * dt;
        let pr = l.path.project(q);
        pr.lat.abs() < l.half_width + 1.2 && (pr.s - sc).abs() < 4.0
    })
}

/// A pedestrian's state at time `t`, `None` once it has left.
fn ped_state(net: &RoadNetwork, p: &Pedestrian, t: f64) -> Option<AgentState> {
    if p.done {
        return None;
    }
    let cw = &net.crosswalks[p.init.crosswalk];
    let len = cw.path.length();
    // Waiting pedestrians stand back from the kerb at different distances.
    let back = 1.0 + 0.9 * (p.init.id % 3) as f64;
    let s = if p.init.forward {
        p.walked - back
    } else {
        len + back - p.walked
    };
    let heading = cw.path.heading_at(s.clamp(0.0, len));
    let yaw = if p.init.forward {
        heading
    } else {
        wrap(heading + std::f64::consts::PI)
    };
    let pos = cw.path.point_at(s) + left(heading) * p.init.offset;
    let walking = t >= p.init.start_t;
    Some(AgentState {
        id: p.init.id,
        kind: AgentKind::Pedestrian,
        x: pos.x,
        y: pos.y,
        yaw,
        v: if walking && !p.blocked {
            p.init.speed
        } else {
            0.0
        },
        length: 0.6,
        width: 0.6,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn idm_brakes_for_a_stopped_leader_and_cruises_when_free() {
        let idm = Idm {
            a: 1.5,
            b: 2.0,
            t: 1.3,
            s0: 2.0,
        };
        assert!(idm.accel(10.0, 10.0, f64::INFINITY, 0.0).abs() < 1e-9);
        assert!(idm.accel(5.0, 10.0, f64::INFINITY, 0.0) > 1.0);
        assert!(idm.accel(10.0, 10.0, 15.0, 10.0) < -3.0);
    }
}
