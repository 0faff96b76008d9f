//! The road network: lanes as centre-line polylines with width, topology, speed limits,
//! traffic lights, crosswalks and drivable intersection areas.
//!
//! It is the simulator's ground truth: traffic and the expert drive on it, the metrics measure
//! against it (drivable area, driving direction, speed limit) and the scene builder samples it
//! into `LanePoint`s. Lane ids are indices into [`RoadNetwork::lanes`].

use std::collections::BTreeSet;

use vigil_interfaces::{LaneKind, LightState};

use crate::geom::{Obb, Polyline, V2, wrap};

/// Spacing of the lane points sent in a `SceneInput`, metres.
pub const SCENE_POINT_SPACING: f64 = 2.5;

/// One lane or connector.
#[derive(Debug, Clone)]
pub struct Lane {
    pub id: u32,
    pub kind: LaneKind,
    /// Centre line in the direction of travel.
    pub path: Polyline,
    pub half_width: f64,
    /// m/s.
    pub speed_limit: f64,
    pub successors: Vec<u32>,
    pub predecessors: Vec<u32>,
    /// Neighbour to the left with the same direction (a lane change target).
    pub left: Option<u32>,
    /// Neighbour to the right with the same direction.
    pub right: Option<u32>,
    /// Traffic light governing the stop line at this lane's end.
    pub light: Option<usize>,
    /// The lane ends at a stop line.
    pub stop_line: bool,
    /// The lane lies inside an intersection.
    pub intersection: bool,
    /// Crosswalks crossing this lane: (crosswalk index, arc length of the crossing centre).
    pub crossings: Vec<(usize, f64)>,
    /// Centre-line points every [`SCENE_POINT_SPACING`] m, for the scene.
    pub samples: Vec<V2>,
}

impl Lane {
    /// Whether vehicles drive on it (lanes and connectors; shoulders are only drivable area).
    pub fn is_road(&self) -> bool {
        matches!(self.kind, LaneKind::Lane | LaneKind::Connector)
    }

    /// Distance from `p` to the lane's polygon (a strip of `half_width` around the centre line
    /// with flat ends), 0 inside.
    pub fn outside_distance(&self, p: V2) -> f64 {
        let pr = self.path.project(p);
        let along = (-pr.s).max(pr.s - self.path.length()).max(0.0);
        let across = (pr.lat.abs() - self.half_width).max(0.0);
        along.hypot(across)
    }
}

/// A fixed-time traffic light.
#[derive(Debug, Clone, PartialEq)]
pub struct TrafficLight {
    /// (end of the phase within the cycle, state), ascending.
    pub phases: Vec<(f64, LightState)>,
    /// Seconds added to the scenario time before taking it modulo the cycle.
    pub offset: f64,
}

impl TrafficLight {
    /// Cycle length, seconds.
    pub fn cycle(&self) -> f64 {
        self.phases.last().map_or(1.0, |p| p.0)
    }
    /// The state at scenario time `t` (seconds).
    pub fn state(&self, t: f64) -> LightState {
        let u = (t + self.offset).rem_euclid(self.cycle());
        self.phases
            .iter()
            .find(|p| u < p.0)
            .map_or(LightState::Red, |p| p.1)
    }
    /// Seconds from `t` until the state next changes.
    pub fn time_to_change(&self, t: f64) -> f64 {
        let u = (t + self.offset).rem_euclid(self.cycle());
        self.phases
            .iter()
            .find(|p| u < p.0)
            .map_or(0.0, |p| p.0 - u)
    }
}

/// A pedestrian crossing: the line pedestrians walk along and its half width.
#[derive(Debug, Clone)]
pub struct Crosswalk {
    pub path: Polyline,
    pub half_width: f64,
}

/// Where a point lies on the network.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Loc {
    pub lane: u32,
    pub s: f64,
    pub lat: f64,
}

/// The whole map of a scenario.
#[derive(Debug, Clone, Default)]
pub struct RoadNetwork {
    pub lanes: Vec<Lane>,
    pub lights: Vec<TrafficLight>,
    pub crosswalks: Vec<Crosswalk>,
    /// Drivable areas beyond the lanes (intersection boxes).
    pub areas: Vec<Obb>,
    /// Pairs of connectors `(a, b)`, `a < b`, whose paths cross or merge.
    pub conflicts: BTreeSet<(u32, u32)>,
}

impl RoadNetwork {
    /// The lane with id `id`.
    pub fn lane(&self, id: u32) -> &Lane {
        &self.lanes[id as usize]
    }

    /// Whether connectors `a` and `b` conflict.
    pub fn conflict(&self, a: u32, b: u32) -> bool {
        self.conflicts.contains(&(a.min(b), a.max(b)))
    }

    /// How far `p` lies outside the drivable area (the union of lane, connector and shoulder
    /// polygons and intersection areas), metres; 0 on it.
    pub fn offroad_distance(&self, p: V2) -> f64 {
        if self.areas.iter().any(|a| a.contains(p)) {
            return 0.0;
        }
        let mut best = f64::INFINITY;
        for l in &self.lanes {
            if l.kind == LaneKind::Crosswalk {
                continue;
            }
            if l.path.bounds_distance(p) - l.half_width >= best {
                continue;
            }
            let d = l.outside_distance(p);
            if d < best {
                best = d;
                if d == 0.0 {
                    return 0.0;
                }
            }
        }
        best
    }

    /// The road lane containing `p` whose direction is closest to `yaw` (ties: nearest centre).
    pub fn locate(&self, p: V2, yaw: f64) -> Option<Loc> {
        let mut best: Option<(f64, Loc)> = None;
        for l in self.lanes.iter().filter(|l| l.is_road()) {
            if l.path.bounds_distance(p) > l.half_width + 0.1 {
                continue;
            }
            let pr = l.path.project(p);
            if pr.lat.abs() > l.half_width + 0.1 || pr.s < -0.05 || pr.s > l.path.length() + 0.05 {
                continue;
            }
            let dh = wrap(l.path.heading_at(pr.s) - yaw).abs();
            let cost = dh + 0.05 * pr.lat.abs();
            if best.as_ref().is_none_or(|b| cost < b.0) {
                best = Some((
                    cost,
                    Loc {
                        lane: l.id,
                        s: pr.s,
                        lat: pr.lat,
                    },
                ));
            }
        }
        best.map(|b| b.1)
    }

    /// Road lanes containing `p` (any direction).
    pub fn lanes_at(&self, p: V2, margin: f64) -> impl Iterator<Item = (u32, f64, f64)> + '_ {
        self.lanes
            .iter()
            .filter(|l| l.is_road())
            .filter_map(move |l| {
                if l.path.bounds_distance(p) > l.half_width + margin {
                    return None;
                }
                let pr = l.path.project(p);
                (pr.lat.abs() <= l.half_width + margin && pr.s >= 0.0 && pr.s <= l.path.length())
                    .then_some((l.id, pr.s, pr.lat))
            })
    }

    /// Rotate every geometry by `rot` about the origin and translate by `t`, so scenarios are
    /// not all axis-aligned at the origin.
    pub fn transform(&mut self, rot: f64, t: V2) {
        let (s, c) = rot.sin_cos();
        let f = |p: V2| V2::new(c * p.x - s * p.y, s * p.x + c * p.y) + t;
        for l in &mut self.lanes {
            l.path = l.path.transformed(rot, t);
            for p in &mut l.samples {
                *p = f(*p);
            }
        }
        for cw in &mut self.crosswalks {
            cw.path = cw.path.transformed(rot, t);
        }
        for a in &mut self.areas {
            a.c = f(a.c);
            a.yaw = wrap(a.yaw + rot);
        }
    }
}

/// What the metrics need of the map: the drivable area and the lane under the ego.
impl vigil_metric::Road for RoadNetwork {
    fn offroad_distance(&self, p: V2) -> f64 {
        RoadNetwork::offroad_distance(self, p)
    }
    fn lane_at(&self, p: V2, yaw: f64) -> Option<vigil_metric::LaneAt> {
        let loc = self.locate(p, yaw)?;
        let l = self.lane(loc.lane);
        Some(vigil_metric::LaneAt {
            lat: loc.lat,
            half_width: l.half_width,
            heading: l.path.heading_at(loc.s),
            speed_limit: (l.kind != LaneKind::Crosswalk).then_some(l.speed_limit),
        })
    }
}

/// Builds a [`RoadNetwork`] lane by lane; `finish` derives samples, crossings and conflicts.
#[derive(Debug, Default)]
pub struct NetBuilder {
    net: RoadNetwork,
}

impl NetBuilder {
    pub fn new() -> Self {
        Self::default()
    }

    /// Add a lane; returns its id.
    pub fn lane(
        &mut self,
        kind: LaneKind,
        path: Polyline,
        half_width: f64,
        speed_limit: f64,
    ) -> u32 {
        let id = self.net.lanes.len() as u32;
        self.net.lanes.push(Lane {
            id,
            kind,
            path,
            half_width,
            speed_limit,
            successors: vec![],
            predecessors: vec![],
            left: None,
            right: None,
            light: None,
            stop_line: false,
            intersection: kind == LaneKind::Connector,
            crossings: vec![],
            samples: vec![],
        });
        id
    }

    /// Mutable access to a lane being built.
    pub fn get(&mut self, id: u32) -> &mut Lane {
        &mut self.net.lanes[id as usize]
    }

    /// `b` follows `a`.
    pub fn link(&mut self, a: u32, b: u32) {
        self.net.lanes[a as usize].successors.push(b);
        self.net.lanes[b as usize].predecessors.push(a);
    }

    /// `l` is the left neighbour of `r`.
    pub fn neighbours(&mut self, l: u32, r: u32) {
        self.net.lanes[r as usize].left = Some(l);
        self.net.lanes[l as usize].right = Some(r);
    }

    pub fn light(&mut self, light: TrafficLight) -> usize {
        self.net.lights.push(light);
        self.net.lights.len() - 1
    }

    pub fn crosswalk(&mut self, path: Polyline, half_width: f64) -> usize {
        self.net.crosswalks.push(Crosswalk { path, half_width });
        self.net.crosswalks.len() - 1
    }

    pub fn area(&mut self, a: Obb) {
        self.net.areas.push(a);
    }

    /// Derive the scene samples, lane–crosswalk crossings and connector conflicts.
    pub fn finish(mut self) -> RoadNetwork {
        let net = &mut self.net;
        for l in &mut net.lanes {
            l.samples = l.path.sample(SCENE_POINT_SPACING);
        }
        for ci in 0..net.crosswalks.len() {
            let pts = net.crosswalks[ci].path.sample(0.5);
            for l in net.lanes.iter_mut().filter(|l| l.is_road()) {
                let hits: Vec<f64> = pts
                    .iter()
                    .filter_map(|p| {
                        let pr = l.path.project(*p);
                        (pr.lat.abs() <= l.half_width && pr.s >= 0.0 && pr.s <= l.path.length())
                            .then_some(pr.s)
                    })
                    .collect();
                if !hits.is_empty() {
                    l.crossings
                        .push((ci, hits.iter().sum::<f64>() / hits.len() as f64));
                }
            }
        }
        let conns: Vec<u32> = net
            .lanes
            .iter()
            .filter(|l| l.kind == LaneKind::Connector)
            .map(|l| l.id)
            .collect();
        for (i, &a) in conns.iter().enumerate() {
            for &b in &conns[i + 1..] {
                let la = &net.lanes[a as usize];
                let lb = &net.lanes[b as usize];
                if la.predecessors.iter().any(|p| lb.predecessors.contains(p)) {
                    continue; // diverging from the same lane: they are never side by side
                }
                let pa = la.path.sample(1.0);
                let close = pa.iter().any(|p| {
                    lb.path.project(*p).dist < 2.2 && {
                        let pr = lb.path.project(*p);
                        pr.s >= 0.0 && pr.s <= lb.path.length()
                    }
                });
                if close {
                    net.conflicts.insert((a, b));
                }
            }
        }
        self.net
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn light_phases() {
        let l = TrafficLight {
            phases: vec![
                (10.0, LightState::Green),
                (13.0, LightState::Yellow),
                (30.0, LightState::Red),
            ],
            offset: 0.0,
        };
        assert_eq!(l.state(0.0), LightState::Green);
        assert_eq!(l.state(11.0), LightState::Yellow);
        assert_eq!(l.state(20.0), LightState::Red);
        assert_eq!(l.state(31.0), LightState::Green);
        assert!((l.time_to_change(12.0) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn offroad_distance_of_a_strip() {
        let mut b = NetBuilder::new();
        b.lane(
            LaneKind::Lane,
            Polyline::new(vec![V2::ZERO, V2::new(100.0, 0.0)]),
            1.75,
            10.0,
        );
        let n = b.finish();
        assert_eq!(n.offroad_distance(V2::new(50.0, 1.0)), 0.0);
        assert!((n.offroad_distance(V2::new(50.0, 2.25)) - 0.5).abs() < 1e-9);
        assert!((n.offroad_distance(V2::new(103.0, 0.0)) - 3.0).abs() < 1e-9);
        assert_eq!(n.locate(V2::new(10.0, 0.5), 0.0).unwrap().lane, 0);
    }
}
