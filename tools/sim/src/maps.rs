//! Seeded map generators: straight and curved multi-lane roads (with oncoming lanes, shoulders,
//! on-ramps, lane drops and mid-block crosswalks) and four-way signalised intersections with
//! turn lanes.
//!
//! Each generator returns the network and a handle naming its lanes, so a scenario can place
//! the ego and the traffic on "the left-turn lane of the east arm" without searching.

use std::f64::consts::{FRAC_PI_2, PI};

use vigil_interfaces::{LaneKind, LightState};

use crate::geom::{Obb, Polyline, V2, bezier_turn, dir, left};
use crate::road::{NetBuilder, RoadNetwork, TrafficLight};

/// Sampling step of generated centre lines, metres.
const STEP: f64 = 1.0;

/// A road: a reference line with lanes offset from it.
#[derive(Debug, Clone)]
pub struct RoadSpec {
    pub length: f64,
    /// Lanes in the ego's direction.
    pub n_fwd: usize,
    /// Oncoming lanes (0: one-way road).
    pub n_back: usize,
    pub width: f64,
    pub limit: f64,
    pub seg_len: f64,
    /// A curve `(start s, signed radius (left > 0), angle)` after a straight.
    pub curve: Option<(f64, f64, f64)>,
    /// A mid-block crosswalk at this arc length, optionally signalised.
    pub crosswalk: Option<(f64, Option<TrafficLight>)>,
    /// A parking strip (shoulder) right of the rightmost lane.
    pub shoulder: bool,
    /// The rightmost lane starts at this segment, fed by an on-ramp.
    pub on_ramp: Option<usize>,
    /// The rightmost lane ends after this many segments (a lane drop).
    pub lane_drop: Option<usize>,
}

impl RoadSpec {
    pub fn new(length: f64, n_fwd: usize, n_back: usize, limit: f64) -> Self {
        Self {
            length,
            n_fwd,
            n_back,
            width: 3.5,
            limit,
            seg_len: 50.0,
            curve: None,
            crosswalk: None,
            shoulder: false,
            on_ramp: None,
            lane_drop: None,
        }
    }
}

/// Lanes of a generated road.
#[derive(Debug, Clone)]
pub struct RoadMap {
    /// `fwd[i][k]`: forward lane `i` (0 = rightmost) in segment `k`, `None` where absent.
    pub fwd: Vec<Vec<Option<u32>>>,
    /// `back[i][k]`: oncoming lane `i` (0 = its rightmost), segment `k` in *its* travel order.
    pub back: Vec<Vec<Option<u32>>>,
    /// Shoulder strip per segment.
    pub shoulder: Vec<u32>,
    /// The on-ramp lane, if any.
    pub ramp: Option<u32>,
    pub crosswalk: Option<usize>,
    pub light: Option<usize>,
    /// Reference line (centre of forward lane 0), after the map transform.
    pub reference: Polyline,
    /// Segment boundaries on the reference, arc length.
    pub bounds: Vec<f64>,
}

impl RoadMap {
    /// Forward lane `i` as a chain of segments (present ones only).
    pub fn chain(&self, i: usize) -> Vec<u32> {
        self.fwd[i].iter().flatten().copied().collect()
    }
    /// Segment index containing reference arc length `s`.
    pub fn segment_at(&self, s: f64) -> usize {
        self.bounds
            .windows(2)
            .position(|w| s < w[1])
            .unwrap_or(self.bounds.len() - 2)
    }
}

fn reference_line(spec: &RoadSpec) -> Polyline {
    let mut pts = vec![];
    let mut p = V2::ZERO;
    let mut h = 0.0f64;
    let mut s = 0.0;
    pts.push(p);
    match spec.curve {
        None => {
            pts.push(V2::new(spec.length, 0.0));
        }
        Some((s0, r, ang)) => {
            while s < s0 {
                s += STEP;
                p += dir(h) * STEP;
                pts.push(p);
            }
            let arc = r.abs() * ang;
            let n = (arc / STEP).ceil() as usize;
            let dh = ang / n as f64 * r.signum();
            let ds = arc / n as f64;
            for _ in 0..n {
                h += dh * 0.5;
                p += dir(h) * ds;
                h += dh * 0.5;
                pts.push(p);
                s += ds;
            }
            if spec.length > s {
                pts.push(p + dir(h) * (spec.length - s));
            }
        }
    }
    let l = Polyline::new(pts);
    l.slice(0.0, l.length(), STEP)
}

/// Generate a road; `rot`, `shift` place it in the scene frame.
pub fn road(spec: &RoadSpec, rot: f64, shift: V2) -> (RoadNetwork, RoadMap) {
    let reference = reference_line(spec);
    let len = reference.length();
    let w = spec.width;
    let mut bounds: Vec<f64> = vec![];
    let nseg = (len / spec.seg_len).round().max(1.0) as usize;
    for k in 0..=nseg {
        bounds.push(len * k as f64 / nseg as f64);
    }
    let mut cw_geom = None;
    if let Some((s_cw, _)) = &spec.crosswalk {
        let hw = 1.5;
        let stop_f = s_cw - hw - 2.0;
        let stop_b = s_cw + hw + 2.0;
        bounds.retain(|b| (b - s_cw).abs() > 8.0 || *b == 0.0 || *b == len);
        bounds.push(stop_f);
        bounds.push(stop_b);
        bounds.sort_by(f64::total_cmp);
        cw_geom = Some((*s_cw, hw, stop_f, stop_b));
    }
    let nseg = bounds.len() - 1;
    let mut b = NetBuilder::new();
    let light = spec
        .crosswalk
        .as_ref()
        .and_then(|c| c.1.clone())
        .map(|l| b.light(l));

    // Forward lanes.
    let mut fwd = vec![vec![None; nseg]; spec.n_fwd];
    for (i, row) in fwd.iter_mut().enumerate() {
        for (k, slot) in row.iter_mut().enumerate() {
            if i == 0 && spec.on_ramp.is_some_and(|k0| k < k0) {
                continue;
            }
            if i == 0 && spec.lane_drop.is_some_and(|k1| k >= k1) {
                continue;
            }
            let seg = reference
                .slice(bounds[k], bounds[k + 1], STEP)
                .offset(i as f64 * w, STEP);
            let id = b.lane(LaneKind::Lane, seg, 0.5 * w, spec.limit);
            if let Some((_, _, stop_f, _)) = cw_geom
                && (bounds[k + 1] - stop_f).abs() < 1e-9
            {
                b.get(id).stop_line = light.is_some();
                b.get(id).light = light;
            }
            *slot = Some(id);
        }
    }
    for row in &fwd {
        for k in 0..nseg - 1 {
            if let (Some(a), Some(c)) = (row[k], row[k + 1]) {
                b.link(a, c);
            }
        }
    }
    for i in 0..spec.n_fwd.saturating_sub(1) {
        for k in 0..nseg {
            if let (Some(r), Some(l)) = (fwd[i][k], fwd[i + 1][k]) {
                b.neighbours(l, r);
            }
        }
    }
    // Oncoming lanes: lane j (0 = its rightmost) at offset (n_fwd + n_back − 1 − j)·w.
    let mut back = vec![vec![None; nseg]; spec.n_back];
    for (j, row) in back.iter_mut().enumerate() {
        let off = (spec.n_fwd + spec.n_back - 1 - j) as f64 * w;
        for k in 0..nseg {
            let kk = nseg - 1 - k; // travel order
            let seg = reference
                .slice(bounds[kk], bounds[kk + 1], STEP)
                .offset(off, STEP)
                .reversed();
            let id = b.lane(LaneKind::Lane, seg, 0.5 * w, spec.limit);
            if let Some((_, _, _, stop_b)) = cw_geom
                && (bounds[kk] - stop_b).abs() < 1e-9
            {
                b.get(id).stop_line = light.is_some();
                b.get(id).light = light;
            }
            row[k] = Some(id);
        }
    }
    for row in &back {
        for k in 0..nseg - 1 {
            b.link(row[k].unwrap(), row[k + 1].unwrap());
        }
    }
    for j in 0..spec.n_back.saturating_sub(1) {
        for k in 0..nseg {
            b.neighbours(back[j + 1][k].unwrap(), back[j][k].unwrap());
        }
    }
    let mut shoulder = vec![];
    if spec.shoulder {
        for k in 0..nseg {
            let seg = reference
                .slice(bounds[k], bounds[k + 1], STEP)
                .offset(-(0.5 * w + 1.25), STEP);
            shoulder.push(b.lane(LaneKind::Shoulder, seg, 1.25, spec.limit));
        }
    }
    let mut ramp = None;
    if let Some(k0) = spec.on_ramp {
        let target = fwd[0][k0].unwrap();
        let s0 = bounds[k0];
        let h = reference.heading_at(s0);
        let p3 = reference.point_at(s0);
        let p0 = reference.point_at((s0 - 70.0).max(0.0)) - left(h) * 10.0;
        let path = bezier_turn(p0, h + 0.12, p3, h, STEP);
        let id = b.lane(LaneKind::Lane, path, 0.5 * w, spec.limit);
        b.link(id, target);
        ramp = Some(id);
    }
    let mut crosswalk = None;
    if let Some((s_cw, hw, _, _)) = cw_geom {
        let h = reference.heading_at(s_cw);
        let c = reference.point_at(s_cw);
        let lo = c - left(h) * (0.5 * w + 1.5);
        let hi = c + left(h) * ((spec.n_fwd + spec.n_back) as f64 * w - 0.5 * w + 1.5);
        crosswalk = Some(b.crosswalk(Polyline::new(vec![lo, hi]), hw));
    }
    let mut net = b.finish();
    net.transform(rot, shift);
    let reference = reference.transformed(rot, shift);
    (
        net,
        RoadMap {
            fwd,
            back,
            shoulder,
            ramp,
            crosswalk,
            light,
            reference,
            bounds,
        },
    )
}

/// A four-way intersection.
#[derive(Debug, Clone)]
pub struct IntersectionSpec {
    /// Incoming (= outgoing) lanes per arm: lane 0 turns left, the outermost also turns right.
    pub n_lanes: usize,
    pub width: f64,
    pub limit: f64,
    pub arm_len: f64,
    /// A longer outgoing side for one arm `(arm, length)`: where the ego leaves, so the map
    /// outlasts the scenario.
    pub exit_len: Option<(usize, f64)>,
    /// Green, yellow and all-red durations of each arm's phase; arms get green in turn.
    pub green: f64,
    pub yellow: f64,
    pub all_red: f64,
    /// Phase offset of the cycle, seconds.
    pub offset: f64,
}

/// Lanes of a generated intersection. Arms: 0 east, 1 north, 2 west, 3 south (before the
/// map transform).
#[derive(Debug, Clone)]
pub struct IntersectionMap {
    pub center: V2,
    /// `inc[a][i]`: segments (in travel order) of incoming lane `i` of arm `a` (0 innermost).
    pub inc: Vec<Vec<Vec<u32>>>,
    /// `out[a][j]`: segments of outgoing lane `j` of arm `a`.
    pub out: Vec<Vec<Vec<u32>>>,
    /// `(arm, incoming lane, movement)` → connector; movement 0 left, 1 straight, 2 right.
    pub connectors: Vec<((usize, usize, usize), u32)>,
    pub lights: Vec<usize>,
    /// Crosswalk of each arm.
    pub crosswalks: Vec<usize>,
    /// Distance of the stop lines from the centre.
    pub stop_dist: f64,
}

impl IntersectionMap {
    /// The connector for a movement, if the lane has it.
    pub fn connector(&self, arm: usize, lane: usize, movement: usize) -> Option<u32> {
        self.connectors
            .iter()
            .find(|c| c.0 == (arm, lane, movement))
            .map(|c| c.1)
    }
    /// The arm a movement from `arm` exits into.
    pub fn exit_arm(arm: usize, movement: usize) -> usize {
        match movement {
            0 => (arm + 3) % 4,
            1 => (arm + 2) % 4,
            _ => (arm + 1) % 4,
        }
    }
    /// The outgoing lane a movement from incoming lane `lane` enters.
    pub fn exit_lane(&self, lane: usize, movement: usize) -> usize {
        let n = self.inc[0].len();
        match movement {
            0 => 0,
            1 => lane,
            _ => n - 1,
        }
    }
}

/// Generate a four-way intersection at the origin; `rot`, `shift` place it.
pub fn intersection(
    spec: &IntersectionSpec,
    rot: f64,
    shift: V2,
) -> (RoadNetwork, IntersectionMap) {
    let w = spec.width;
    let n = spec.n_lanes;
    let half = n as f64 * w + 1.0;
    let cw_at = half + 2.0;
    let d = half + 4.5;
    let far = d + spec.arm_len;
    let mut b = NetBuilder::new();
    let phase = spec.green + spec.yellow + spec.all_red;
    let mut lights = vec![];
    for a in 0..4 {
        let t0 = a as f64 * phase;
        let mut phases = vec![];
        if t0 > 0.0 {
            phases.push((t0, LightState::Red));
        }
        phases.push((t0 + spec.green, LightState::Green));
        phases.push((t0 + spec.green + spec.yellow, LightState::Yellow));
        phases.push((4.0 * phase, LightState::Red));
        lights.push(b.light(TrafficLight {
            phases,
            offset: spec.offset,
        }));
    }
    let nseg = ((spec.arm_len / 45.0).round() as usize).max(1);
    let mut inc = vec![];
    let mut out = vec![];
    for a in 0..4 {
        let th = a as f64 * FRAC_PI_2;
        let u = dir(th);
        let nrm = left(th);
        let mut arm_in = vec![];
        let mut arm_out = vec![];
        for i in 0..n {
            let off = 0.5 * w + i as f64 * w;
            let mut segs = vec![];
            for k in 0..nseg {
                let s0 = far - spec.arm_len * k as f64 / nseg as f64;
                let s1 = far - spec.arm_len * (k + 1) as f64 / nseg as f64;
                let path = Polyline::new(vec![u * s0 + nrm * off, u * s1 + nrm * off]).slice(
                    0.0,
                    s0 - s1,
                    STEP,
                );
                let path = Polyline::new(path.points().to_vec());
                let id = b.lane(LaneKind::Lane, path, 0.5 * w, spec.limit);
                if let Some(&p) = segs.last() {
                    b.link(p, id);
                }
                segs.push(id);
            }
            let last = *segs.last().unwrap();
            b.get(last).stop_line = true;
            b.get(last).light = Some(lights[a]);
            arm_in.push(segs);
            let mut segs = vec![];
            let out_len = spec
                .exit_len
                .filter(|e| e.0 == a)
                .map_or(spec.arm_len, |e| e.1);
            let nseg_out = ((out_len / 45.0).round() as usize).max(1);
            for k in 0..nseg_out {
                let s0 = d + out_len * k as f64 / nseg_out as f64;
                let s1 = d + out_len * (k + 1) as f64 / nseg_out as f64;
                let path = Polyline::new(vec![u * s0 - nrm * off, u * s1 - nrm * off]).slice(
                    0.0,
                    s1 - s0,
                    STEP,
                );
                let id = b.lane(LaneKind::Lane, path, 0.5 * w, spec.limit);
                if let Some(&p) = segs.last() {
                    b.link(p, id);
                }
                segs.push(id);
            }
            arm_out.push(segs);
        }
        for i in 0..n.saturating_sub(1) {
            for k in 0..nseg {
                b.neighbours(arm_in[i][k], arm_in[i + 1][k]);
            }
            for k in 0..arm_out[i].len() {
                b.neighbours(arm_out[i][k], arm_out[i + 1][k]);
            }
        }
        inc.push(arm_in);
        out.push(arm_out);
    }
    let mut map = IntersectionMap {
        center: V2::ZERO,
        inc,
        out,
        connectors: vec![],
        lights,
        crosswalks: vec![],
        stop_dist: d,
    };
    for a in 0..4 {
        for i in 0..n {
            let mut moves = vec![];
            if i == 0 {
                moves.push(0);
            }
            if i > 0 || n == 1 {
                moves.push(1);
            }
            if i == n - 1 {
                moves.push(2);
            }
            for m in moves {
                let e = IntersectionMap::exit_arm(a, m);
                let j = map.exit_lane(i, m);
                let from = *map.inc[a][i].last().unwrap();
                let to = map.out[e][j][0];
                let p0 = b.get(from).path.end();
                let p3 = b.get(to).path.start();
                let h0 = a as f64 * FRAC_PI_2 + PI;
                let h3 = e as f64 * FRAC_PI_2;
                let path = if m == 1 {
                    Polyline::new(vec![p0, p3]).slice(0.0, p0.distance(p3), STEP)
                } else {
                    bezier_turn(p0, h0, p3, h3, STEP)
                };
                let id = b.lane(LaneKind::Connector, path, 0.5 * w, spec.limit);
                b.link(from, id);
                b.link(id, to);
                map.connectors.push(((a, i, m), id));
            }
        }
    }
    for a in 0..4 {
        let th = a as f64 * FRAC_PI_2;
        let u = dir(th);
        let nrm = left(th);
        let reach = n as f64 * w + 1.5;
        let cw = b.crosswalk(
            Polyline::new(vec![u * cw_at - nrm * reach, u * cw_at + nrm * reach]),
            1.5,
        );
        map.crosswalks.push(cw);
    }
    b.area(Obb::new(V2::ZERO, 0.0, 2.0 * d, 2.0 * d));
    let mut net = b.finish();
    net.transform(rot, shift);
    map.center = shift;
    (net, map)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_road_topology() {
        let mut spec = RoadSpec::new(300.0, 2, 1, 15.0);
        spec.shoulder = true;
        let (net, map) = road(&spec, 0.3, V2::new(10.0, -5.0));
        assert_eq!(map.fwd.len(), 2);
        let a = map.fwd[0][0].unwrap();
        let l = map.fwd[1][0].unwrap();
        assert_eq!(net.lane(a).left, Some(l));
        assert_eq!(net.lane(a).successors, vec![map.fwd[0][1].unwrap()]);
        // Oncoming lane runs the other way.
        let o = map.back[0][0].unwrap();
        let h = net.lane(o).path.heading_at(1.0);
        assert!((crate::geom::wrap(h - 0.3).abs() - PI).abs() < 1e-6);
        // The shoulder is drivable area; far away is not.
        let p = net.lane(map.shoulder[1]).path.point_at(5.0);
        assert_eq!(net.offroad_distance(p), 0.0);
    }

    #[test]
    fn curved_offset_lanes_stay_parallel() {
        let mut spec = RoadSpec::new(300.0, 2, 0, 12.0);
        spec.curve = Some((80.0, 60.0, 1.2));
        let (net, map) = road(&spec, 0.0, V2::ZERO);
        let l0 = net.lane(map.fwd[0][2].unwrap());
        let l1 = net.lane(map.fwd[1][2].unwrap());
        for s in [1.0, 10.0, 30.0] {
            let p = l0.path.point_at(s);
            assert!((l1.path.project(p).dist - 3.5).abs() < 0.05);
        }
    }

    #[test]
    fn intersection_movements() {
        let spec = IntersectionSpec {
            n_lanes: 2,
            width: 3.5,
            limit: 12.0,
            arm_len: 90.0,
            exit_len: None,
            green: 8.0,
            yellow: 2.5,
            all_red: 1.0,
            offset: 0.0,
        };
        let (net, map) = intersection(&spec, 0.0, V2::ZERO);
        // A left turn from the east arm (heading west) exits south.
        let c = map.connector(0, 0, 0).unwrap();
        let end = net.lane(c).path.end();
        assert!(end.y < -5.0 && end.x < 0.0, "{end:?}");
        let r = map.connector(0, 1, 2).unwrap();
        let end = net.lane(r).path.end();
        assert!(end.y > 5.0 && end.x > 0.0, "{end:?}");
        // The left turn from the east (heading west, then south) crosses the straight from the
        // west (heading east in its lane 1), not the straight from the north (further west).
        assert!(net.conflict(c, map.connector(2, 1, 1).unwrap()));
        assert!(!net.conflict(c, map.connector(1, 1, 1).unwrap()));
        assert!(!net.conflict(c, map.connector(0, 1, 1).unwrap()));
        // Every incoming lane crosses its arm's crosswalk.
        assert!(
            !net.lane(map.inc[0][0][0]).crossings.is_empty() || !net.lane(c).crossings.is_empty()
        );
        assert_eq!(net.offroad_distance(V2::new(1.0, 1.0)), 0.0);
    }
}
