//! nuPlan's closed-loop score, per scenario.
//!
//! score = Π multipliers × weighted mean of the rest, with
//! - multipliers: `no_ego_at_fault_collisions`, `drivable_area_compliance`,
//!   `driving_direction_compliance`, `ego_is_making_progress`;
//! - weighted: `ego_progress` (5), `time_to_collision_within_bound` (5),
//!   `speed_limit_compliance` (4), `ego_is_comfortable` (2).
//!
//! The thresholds are nuPlan's (see DESIGN.md §6); the logic follows nuPlan's metric code as
//! closely as a simulator without its map API allows, and each function documents where it
//! departs.

use serde::Serialize;
use vigil_interfaces::AgentKind;

use crate::agent::{AgentState, EgoShape, EgoState};
use crate::geom::{Obb, Polyline, V2, dir, wrap};
use crate::{DT, Road};

/// Speed below which the ego (or another agent) counts as stopped, m/s (nuPlan's 5e-2).
pub const STOPPED_SPEED: f64 = 0.05;
/// Largest tolerated distance of a footprint corner outside the drivable area, m.
pub const DRIVABLE_MARGIN: f64 = 0.3;
/// Driving-direction thresholds over a 1 s window, m.
pub const WRONG_WAY_OK: f64 = 2.0;
pub const WRONG_WAY_BAD: f64 = 6.0;
/// The ego must make this fraction of the expert's progress.
pub const MIN_PROGRESS_RATIO: f64 = 0.2;
/// Below this expert progress the progress metrics are 1, m.
pub const MIN_EXPERT_PROGRESS: f64 = 5.0;
/// TTC bound, seconds, and the projection horizon and step.
pub const TTC_BOUND: f64 = 0.95;
pub const TTC_HORIZON: f64 = 1.0;
pub const TTC_STEP: f64 = 0.1;
/// Normaliser of the speed-limit violation, m/s.
pub const MAX_OVERSPEED: f64 = 2.23;
/// Comfort bounds.
pub const MIN_LON_ACCEL: f64 = -4.05;
pub const MAX_LON_ACCEL: f64 = 2.40;
pub const MAX_LAT_ACCEL: f64 = 4.89;
pub const MAX_JERK: f64 = 8.37;
pub const MAX_LON_JERK: f64 = 4.13;
pub const MAX_YAW_RATE: f64 = 0.95;
pub const MAX_YAW_ACCEL: f64 = 1.93;
/// Savitzky–Golay window (samples) and polynomial order of the comfort signals.
pub const SG_WINDOW: usize = 15;
pub const SG_ORDER: usize = 2;
/// Weights of the weighted metrics.
pub const W_PROGRESS: f64 = 5.0;
pub const W_TTC: f64 = 5.0;
pub const W_SPEED: f64 = 4.0;
pub const W_COMFORT: f64 = 2.0;

/// How a collision came about (nuPlan's `CollisionType`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CollisionType {
    StoppedEgo,
    StoppedTrack,
    ActiveFront,
    ActiveRear,
    ActiveLateral,
}

/// One collision (the first tick of contact with an object).
#[derive(Debug, Clone, Serialize)]
pub struct Collision {
    pub tick: usize,
    /// Agent id, or `obstacle:N`.
    pub with: String,
    pub kind: String,
    pub collision_type: CollisionType,
    pub at_fault: bool,
}

/// Extremes of the comfort signals.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct ComfortExtremes {
    pub min_lon_accel: f64,
    pub max_lon_accel: f64,
    pub max_abs_lat_accel: f64,
    pub max_abs_jerk: f64,
    pub max_abs_lon_jerk: f64,
    pub max_abs_yaw_rate: f64,
    pub max_abs_yaw_accel: f64,
}

/// Every metric of one scenario run.
#[derive(Debug, Clone, Serialize)]
pub struct ScenarioMetrics {
    pub no_ego_at_fault_collisions: f64,
    pub drivable_area_compliance: f64,
    pub driving_direction_compliance: f64,
    pub ego_is_making_progress: f64,
    pub ego_progress: f64,
    pub time_to_collision_within_bound: f64,
    pub speed_limit_compliance: f64,
    pub ego_is_comfortable: f64,
    pub score: f64,
    pub at_fault_collision: bool,
    pub offroad: bool,
    pub collisions: Vec<Collision>,
    pub max_offroad_m: f64,
    pub max_wrong_way_m: f64,
    pub ego_progress_m: f64,
    pub expert_progress_m: f64,
    /// Smallest TTC seen (`null` when never below the horizon).
    pub min_ttc_s: Option<f64>,
    pub mean_overspeed: f64,
    pub comfort: ComfortExtremes,
}

/// Inputs of the metrics of one run.
pub struct MetricInput<'a> {
    pub road: &'a dyn Road,
    pub shape: EgoShape,
    /// Driven ego states, ticks `0..=T`.
    pub ego: &'a [EgoState],
    /// Agents at each tick.
    pub frames: &'a [Vec<AgentState>],
    /// Footprints of the static obstacles.
    pub obstacles: &'a [Obb],
    /// The expert's logged ego states over the same ticks.
    pub expert: &'a [EgoState],
}

/// Savitzky–Golay estimate of the `deriv`-th derivative of `y` (sampled every `dt`), with
/// `window` samples and polynomial `order` ≤ 2; at the edges the polynomial fitted to the
/// first / last window is evaluated (scipy's `mode="interp"`, which nuPlan uses).
pub fn savgol(y: &[f64], dt: f64, window: usize, order: usize, deriv: usize) -> Vec<f64> {
    let n = y.len();
    if n == 0 {
        return vec![];
    }
    let w = window
        .min(n | 1)
        .min(if n % 2 == 1 { n } else { n - 1 })
        .max(1);
    let order = order.min(w.saturating_sub(1)).min(2);
    let half = w / 2;
    (0..n)
        .map(|i| {
            let lo = i.saturating_sub(half).min(n - w);
            // Least squares in x = (j − i)·dt: normal equations of the monomials 1, x, x².
            let m = order + 1;
            let mut ata = [[0.0f64; 3]; 3];
            let mut atb = [0.0f64; 3];
            for j in lo..lo + w {
                let x = (j as f64 - i as f64) * dt;
                let pw = [1.0, x, x * x];
                for r in 0..m {
                    for c in 0..m {
                        ata[r][c] += pw[r] * pw[c];
                    }
                    atb[r] += pw[r] * y[j];
                }
            }
            let coef = solve(&ata, &atb, m);
            match deriv {
                0 => coef[0],
                1 => coef[1],
                2 => 2.0 * coef[2],
                _ => 0.0,
            }
        })
        .collect()
}

fn solve(a: &[[f64; 3]; 3], b: &[f64; 3], m: usize) -> [f64; 3] {
    let mut a = *a;
    let mut b = *b;
    for c in 0..m {
        let p = (c..m)
            .max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))
            .unwrap();
        a.swap(c, p);
        b.swap(c, p);
        if a[c][c].abs() < 1e-15 {
            continue;
        }
        for r in 0..m {
            if r != c {
                let f = a[r][c] / a[c][c];
                for k in c..m {
                    a[r][k] -= f * a[c][k];
                }
                b[r] -= f * b[c];
            }
        }
    }
    let mut x = [0.0; 3];
    for c in 0..m {
        x[c] = if a[c][c].abs() < 1e-15 {
            0.0
        } else {
            b[c] / a[c][c]
        };
    }
    x
}

fn unwrap_angles(a: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(a.len());
    let mut acc = 0.0;
    for (i, &x) in a.iter().enumerate() {
        if i == 0 {
            acc = x;
        } else {
            acc += wrap(x - a[i - 1]);
        }
        out.push(acc);
    }
    out
}

/// Comfort signals from driven states (nuPlan's `ego_is_comfortable`): accelerations,
/// jerks, yaw rate and acceleration via Savitzky–Golay derivatives.
pub fn comfort(ego: &[EgoState]) -> (bool, ComfortExtremes) {
    if ego.len() < 3 {
        return (true, ComfortExtremes::default());
    }
    let v: Vec<f64> = ego.iter().map(|e| e.v).collect();
    let yaw = unwrap_angles(&ego.iter().map(|e| e.yaw).collect::<Vec<_>>());
    let lon = savgol(&v, DT, SG_WINDOW, SG_ORDER, 1);
    let yaw_rate = savgol(&yaw, DT, SG_WINDOW, SG_ORDER, 1);
    let yaw_acc = savgol(&yaw, DT, SG_WINDOW, SG_ORDER, 2);
    let vs = savgol(&v, DT, SG_WINDOW, SG_ORDER, 0);
    let lat: Vec<f64> = vs.iter().zip(&yaw_rate).map(|(v, w)| v * w).collect();
    let mag: Vec<f64> = lon.iter().zip(&lat).map(|(a, b)| a.hypot(*b)).collect();
    let jerk = savgol(&mag, DT, SG_WINDOW, SG_ORDER, 1);
    let lon_jerk = savgol(&lon, DT, SG_WINDOW, SG_ORDER, 1);
    let absmax = |x: &[f64]| x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let ex = ComfortExtremes {
        min_lon_accel: lon.iter().copied().fold(f64::INFINITY, f64::min),
        max_lon_accel: lon.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        max_abs_lat_accel: absmax(&lat),
        max_abs_jerk: absmax(&jerk),
        max_abs_lon_jerk: absmax(&lon_jerk),
        max_abs_yaw_rate: absmax(&yaw_rate),
        max_abs_yaw_accel: absmax(&yaw_acc),
    };
    let ok = ex.min_lon_accel >= MIN_LON_ACCEL
        && ex.max_lon_accel <= MAX_LON_ACCEL
        && ex.max_abs_lat_accel <= MAX_LAT_ACCEL
        && ex.max_abs_jerk <= MAX_JERK
        && ex.max_abs_lon_jerk <= MAX_LON_JERK
        && ex.max_abs_yaw_rate <= MAX_YAW_RATE
        && ex.max_abs_yaw_accel <= MAX_YAW_ACCEL;
    (ok, ex)
}

/// Whether the ego straddles lanes or is off the lanes: a lateral collision is then its fault.
fn ego_in_multiple_lanes_or_offroad(road: &dyn Road, ego: &EgoState, shape: &EgoShape) -> bool {
    match road.lane_at(ego.pos(), ego.yaw) {
        None => true,
        Some(l) => l.lat.abs() + 0.5 * shape.width > l.half_width + 0.1,
    }
}

/// nuPlan's collision classification and fault.
fn classify(
    ego: &EgoState,
    shape: &EgoShape,
    other: &Obb,
    other_v: f64,
    is_static: bool,
    road: &dyn Road,
) -> (CollisionType, bool) {
    let eb = shape.bbox(ego);
    if ego.v < STOPPED_SPEED {
        return (CollisionType::StoppedEgo, false);
    }
    if is_static || other_v < STOPPED_SPEED {
        return (CollisionType::StoppedTrack, true);
    }
    let (f0, f1) = eb.front_edge();
    if other.intersects_segment(f0, f1) {
        return (CollisionType::ActiveFront, true);
    }
    let (r0, r1) = eb.rear_edge();
    if other.intersects_segment(r0, r1) {
        return (CollisionType::ActiveRear, false);
    }
    (
        CollisionType::ActiveLateral,
        ego_in_multiple_lanes_or_offroad(road, ego, shape),
    )
}

/// Collisions: new contacts only (nuPlan counts each object once while in contact).
pub fn collisions(inp: &MetricInput<'_>) -> Vec<Collision> {
    let mut out = vec![];
    let mut touching: Vec<String> = vec![];
    for (k, ego) in inp.ego.iter().enumerate() {
        let eb = inp.shape.bbox(ego);
        let mut now: Vec<String> = vec![];
        for a in &inp.frames[k] {
            let ab = a.bbox();
            if !eb.overlaps(&ab) {
                continue;
            }
            let key = a.id.to_string();
            if !touching.contains(&key) {
                let (ct, fault) = classify(ego, &inp.shape, &ab, a.v, false, inp.road);
                out.push(Collision {
                    tick: k,
                    with: key.clone(),
                    kind: a.kind.name().into(),
                    collision_type: ct,
                    at_fault: fault,
                });
            }
            now.push(key);
        }
        for (j, o) in inp.obstacles.iter().enumerate() {
            if !eb.overlaps(o) {
                continue;
            }
            let key = format!("obstacle:{j}");
            if !touching.contains(&key) {
                let (ct, fault) = classify(ego, &inp.shape, o, 0.0, true, inp.road);
                out.push(Collision {
                    tick: k,
                    with: key.clone(),
                    kind: "static".into(),
                    collision_type: ct,
                    at_fault: fault,
                });
            }
            now.push(key);
        }
        touching = now;
    }
    out
}

/// `no_ego_at_fault_collisions`: 0 with any at-fault collision with a vehicle, pedestrian or
/// cyclist; each at-fault collision with a static object takes 0.5.
pub fn collision_score(c: &[Collision]) -> f64 {
    let at_fault = c.iter().filter(|c| c.at_fault);
    let mut statics = 0;
    for c in at_fault {
        if c.kind == "static" {
            statics += 1;
        } else {
            return 0.0;
        }
    }
    (1.0 - 0.5 * statics as f64).max(0.0)
}

/// Largest distance of any footprint corner outside the drivable area over the run.
pub fn max_offroad(inp: &MetricInput<'_>) -> f64 {
    inp.ego
        .iter()
        .map(|e| {
            inp.shape
                .bbox(e)
                .corners()
                .iter()
                .map(|c| inp.road.offroad_distance(*c))
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max)
}

/// Largest progress against the lane direction within any 1 s window, m.
pub fn max_wrong_way(inp: &MetricInput<'_>) -> f64 {
    let mut deltas = vec![0.0; inp.ego.len()];
    for k in 1..inp.ego.len() {
        let (a, b) = (inp.ego[k - 1].pos(), inp.ego[k].pos());
        if let Some(l) = inp.road.lane_at(b, inp.ego[k].yaw) {
            deltas[k] = (b - a).dot(dir(l.heading));
        }
    }
    let win = (1.0 / DT).round() as usize;
    let mut worst: f64 = 0.0;
    for k in 0..deltas.len() {
        let lo = (k + 1).saturating_sub(win);
        let sum: f64 = deltas[lo..=k].iter().sum();
        worst = worst.max(-sum);
    }
    worst
}

/// Progress of `states` along the reference path, m.
fn progress_along(path: &Polyline, states: &[EgoState]) -> f64 {
    let mut s = path.project_near(states[0].pos(), 0.0, 30.0).s;
    let s0 = s;
    for e in &states[1..] {
        let pr = path.project_near(e.pos(), s - 5.0, s + 30.0);
        s = pr.s.max(s - 5.0);
    }
    s - s0
}

/// `(ego progress, expert progress)` along the expert's driven path, m.
pub fn progress(inp: &MetricInput<'_>) -> (f64, f64) {
    let mut pts: Vec<V2> = vec![];
    for e in inp.expert {
        if pts.last().is_none_or(|p: &V2| p.distance(e.pos()) > 0.05) {
            pts.push(e.pos());
        }
    }
    let last = inp.expert.last().unwrap();
    let expert_len: f64 = pts.windows(2).map(|w| w[0].distance(w[1])).sum();
    if pts.len() < 2 {
        pts = vec![last.pos() - dir(last.yaw) * 0.1];
        pts.push(last.pos());
    }
    // Extend ahead so an ego that gets further than the expert is measured too.
    let end = *pts.last().unwrap();
    pts.push(end + dir(last.yaw) * 200.0);
    let path = Polyline::new(pts);
    (progress_along(&path, inp.ego), expert_len)
}

/// Minimum time to collision over the run (nuPlan's `time_to_collision_within_bound`):
/// ego and objects projected at constant velocity up to 1 s; ticks where the ego is stopped,
/// objects already in contact and objects behind the ego are skipped.
pub fn min_ttc(inp: &MetricInput<'_>) -> Option<f64> {
    let mut best: Option<f64> = None;
    let steps = (TTC_HORIZON / TTC_STEP).round() as usize;
    for (k, ego) in inp.ego.iter().enumerate() {
        if ego.v < STOPPED_SPEED {
            continue;
        }
        let eb = inp.shape.bbox(ego);
        let ev = dir(ego.yaw) * ego.v;
        let reach = ego.v * TTC_HORIZON + 10.0;
        let mut objs: Vec<(Obb, V2)> = inp.frames[k].iter().map(|a| (a.bbox(), a.vel())).collect();
        objs.extend(inp.obstacles.iter().map(|o| (*o, V2::ZERO)));
        for (ob, ov) in objs {
            let rel = ob.c - eb.c;
            if rel.length() > reach + ov.length() * TTC_HORIZON + 10.0 {
                continue;
            }
            if eb.overlaps(&ob) {
                continue;
            }
            // Behind the ego: more than 150° from its heading.
            if rel.length() > 1e-6 && wrap(rel.y.atan2(rel.x) - ego.yaw).abs() > 150f64.to_radians()
            {
                continue;
            }
            for j in 1..=steps {
                let t = j as f64 * TTC_STEP;
                let e2 = Obb {
                    c: eb.c + ev * t,
                    ..eb
                };
                let o2 = Obb {
                    c: ob.c + ov * t,
                    ..ob
                };
                if e2.overlaps(&o2) {
                    if best.is_none_or(|b| t < b) {
                        best = Some(t);
                    }
                    break;
                }
            }
        }
    }
    best
}

/// Mean overspeed over the run, m/s (the speed limit of the lane the ego is on; none off lanes).
pub fn mean_overspeed(inp: &MetricInput<'_>) -> f64 {
    let mut sum = 0.0;
    for e in inp.ego {
        if let Some(limit) = inp.road.lane_at(e.pos(), e.yaw).and_then(|l| l.speed_limit) {
            sum += (e.v - limit).max(0.0);
        }
    }
    sum / inp.ego.len().max(1) as f64
}

/// Compute every metric and the score of one run.
pub fn evaluate(inp: &MetricInput<'_>) -> ScenarioMetrics {
    let coll = collisions(inp);
    let no_collision = collision_score(&coll);
    let offroad = max_offroad(inp);
    let drivable = if offroad > DRIVABLE_MARGIN { 0.0 } else { 1.0 };
    let wrong = max_wrong_way(inp);
    let direction = if wrong < WRONG_WAY_OK {
        1.0
    } else if wrong < WRONG_WAY_BAD {
        0.5
    } else {
        0.0
    };
    let (ego_p, exp_p) = progress(inp);
    let ratio = if exp_p < MIN_EXPERT_PROGRESS {
        1.0
    } else {
        (ego_p / exp_p).clamp(0.0, 1.0)
    };
    let making = if exp_p < MIN_EXPERT_PROGRESS || ego_p / exp_p >= MIN_PROGRESS_RATIO {
        1.0
    } else {
        0.0
    };
    let ttc = min_ttc(inp);
    let ttc_ok = if ttc.is_none_or(|t| t >= TTC_BOUND) {
        1.0
    } else {
        0.0
    };
    let over = mean_overspeed(inp);
    let speed = (1.0 - over / MAX_OVERSPEED).max(0.0);
    let (comfy, ex) = comfort(inp.ego);
    let comfortable = if comfy { 1.0 } else { 0.0 };
    let mult = no_collision * drivable * direction * making;
    let weighted =
        (W_PROGRESS * ratio + W_TTC * ttc_ok + W_SPEED * speed + W_COMFORT * comfortable)
            / (W_PROGRESS + W_TTC + W_SPEED + W_COMFORT);
    ScenarioMetrics {
        no_ego_at_fault_collisions: no_collision,
        drivable_area_compliance: drivable,
        driving_direction_compliance: direction,
        ego_is_making_progress: making,
        ego_progress: ratio,
        time_to_collision_within_bound: ttc_ok,
        speed_limit_compliance: speed,
        ego_is_comfortable: comfortable,
        score: mult * weighted,
        at_fault_collision: coll.iter().any(|c| c.at_fault),
        offroad: drivable == 0.0,
        collisions: coll,
        max_offroad_m: offroad,
        max_wrong_way_m: wrong,
        ego_progress_m: ego_p,
        expert_progress_m: exp_p,
        min_ttc_s: ttc,
        mean_overspeed: over,
        comfort: ex,
    }
}

/// Agent kinds that are vulnerable road users (for reports).
pub fn is_vru(k: AgentKind) -> bool {
    matches!(k, AgentKind::Pedestrian | AgentKind::Cyclist)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::LaneAt;

    const SHAPE: EgoShape = EgoShape {
        length: 4.8,
        width: 1.9,
        wheelbase: 2.9,
    };

    /// A straight 300 m lane along +x (x in −50…250, |y| ≤ 1.75, limit 15 m/s) and an oncoming
    /// one at y = 3.5: the road of the tests, written out here independently of any simulator.
    struct TwoLanes;

    impl Road for TwoLanes {
        fn offroad_distance(&self, p: V2) -> f64 {
            let dx = (-50.0 - p.x).max(p.x - 250.0).max(0.0);
            let dy = (-1.75 - p.y).max(p.y - 5.25).max(0.0);
            dx.hypot(dy)
        }
        fn lane_at(&self, p: V2, yaw: f64) -> Option<LaneAt> {
            if !(-50.0..=250.0).contains(&p.x) {
                return None;
            }
            // Lanes containing p (0.1 m tolerance), the one whose direction is closest to yaw.
            let lanes = [(0.0, 0.0), (3.5, std::f64::consts::PI)];
            lanes
                .iter()
                .filter(|(c, _)| (p.y - c).abs() <= 1.85)
                .map(|&(c, h)| (wrap(h - yaw).abs() + 0.05 * (p.y - c).abs(), c, h))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .map(|(_, c, h)| LaneAt {
                    lat: if h == 0.0 { p.y - c } else { c - p.y },
                    half_width: 1.75,
                    heading: h,
                    speed_limit: Some(15.0),
                })
        }
    }

    /// Constant-acceleration drive along +x at lateral offset `y`.
    fn drive(x0: f64, y: f64, v0: f64, accel: impl Fn(usize) -> f64, n: usize) -> Vec<EgoState> {
        let mut out = vec![];
        let (mut x, mut v) = (x0, v0);
        for k in 0..n {
            let a = accel(k);
            out.push(EgoState {
                x,
                y,
                yaw: 0.0,
                v,
                a,
                steer: 0.0,
            });
            x += v * DT + 0.5 * a * DT * DT;
            v = (v + a * DT).max(0.0);
        }
        out
    }

    fn car(id: u32, x: f64, y: f64, v: f64) -> AgentState {
        AgentState {
            id,
            kind: AgentKind::Vehicle,
            x,
            y,
            yaw: 0.0,
            v,
            length: 4.5,
            width: 1.8,
        }
    }

    fn eval(ego: &[EgoState], frames: &[Vec<AgentState>], expert: &[EgoState]) -> ScenarioMetrics {
        evaluate(&MetricInput {
            road: &TwoLanes,
            shape: SHAPE,
            ego,
            frames,
            obstacles: &[],
            expert,
        })
    }

    #[test]
    fn rear_end_the_ego_causes_is_at_fault() {
        // Ego at 10 m/s runs into a lead at 4 m/s.
        let ego = drive(0.0, 0.0, 10.0, |_| 0.0, 151);
        let frames: Vec<Vec<AgentState>> = (0..151)
            .map(|k| vec![car(7, 20.0 + 4.0 * k as f64 * DT, 0.0, 4.0)])
            .collect();
        let m = eval(&ego, &frames, &ego);
        assert_eq!(m.collisions.len(), 1, "{:?}", m.collisions);
        assert_eq!(m.collisions[0].collision_type, CollisionType::ActiveFront);
        assert!(m.collisions[0].at_fault);
        assert_eq!(m.no_ego_at_fault_collisions, 0.0);
        assert_eq!(m.score, 0.0);
        assert_eq!(m.time_to_collision_within_bound, 0.0);
    }

    #[test]
    fn rear_end_the_ego_suffers_is_not_at_fault() {
        // Ego at 4 m/s in its lane, hit from behind by a follower at 10 m/s.
        let ego = drive(20.0, 0.0, 4.0, |_| 0.0, 151);
        let frames: Vec<Vec<AgentState>> = (0..151)
            .map(|k| vec![car(7, 10.0 * k as f64 * DT, 0.0, 10.0)])
            .collect();
        let m = eval(&ego, &frames, &ego);
        assert_eq!(m.collisions.len(), 1, "{:?}", m.collisions);
        assert_eq!(m.collisions[0].collision_type, CollisionType::ActiveRear);
        assert!(!m.collisions[0].at_fault);
        assert_eq!(m.no_ego_at_fault_collisions, 1.0);
        // The follower is behind the ego: no TTC violation either.
        assert_eq!(m.time_to_collision_within_bound, 1.0);
        assert!(m.score > 0.99, "{}", m.score);
        // Hit while stopped: not at fault either.
        let ego = drive(20.0, 0.0, 0.0, |_| 0.0, 151);
        let m = eval(&ego, &frames, &ego);
        assert_eq!(m.collisions[0].collision_type, CollisionType::StoppedEgo);
        assert!(!m.at_fault_collision);
    }

    #[test]
    fn static_object_collision_halves() {
        let ego = drive(0.0, 0.0, 8.0, |_| 0.0, 151);
        let obstacles = [Obb::new(V2::new(60.0, 0.0), 0.0, 4.5, 1.8)];
        let frames = vec![vec![]; 151];
        let m = evaluate(&MetricInput {
            road: &TwoLanes,
            shape: SHAPE,
            ego: &ego,
            frames: &frames,
            obstacles: &obstacles,
            expert: &ego,
        });
        assert_eq!(m.no_ego_at_fault_collisions, 0.5);
    }

    #[test]
    fn half_metre_excursion_fails_drivable_area() {
        // Lane half width 1.75, ego half width 0.95, no lane to the right: a right corner at
        // y = −(1.75 + 0.5) sits 0.5 m outside.
        let y = -(1.75 + 0.5 - 0.95);
        let ego = drive(0.0, y, 8.0, |_| 0.0, 151);
        let frames = vec![vec![]; 151];
        let m = eval(&ego, &frames, &ego);
        assert!((m.max_offroad_m - 0.5).abs() < 1e-6, "{}", m.max_offroad_m);
        assert_eq!(m.drivable_area_compliance, 0.0);
        assert!(m.offroad);
        assert_eq!(m.score, 0.0);
        // 0.2 m out is tolerated.
        let ego = drive(0.0, -(1.75 + 0.2 - 0.95), 8.0, |_| 0.0, 151);
        assert_eq!(eval(&ego, &frames, &ego).drivable_area_compliance, 1.0);
    }

    #[test]
    fn hard_braking_is_uncomfortable() {
        let frames = vec![vec![]; 151];
        let smooth = drive(
            0.0,
            0.0,
            10.0,
            |k| if (50..80).contains(&k) { -2.0 } else { 0.0 },
            151,
        );
        let m = eval(&smooth, &frames, &smooth);
        assert_eq!(m.ego_is_comfortable, 1.0, "{:?}", m.comfort);
        let harsh = drive(
            0.0,
            0.0,
            12.0,
            |k| if (50..70).contains(&k) { -6.0 } else { 0.0 },
            151,
        );
        let m = eval(&harsh, &frames, &harsh);
        assert_eq!(m.ego_is_comfortable, 0.0);
        assert!(m.comfort.min_lon_accel < MIN_LON_ACCEL);
        // Comfort only weighs 2 of 16.
        assert!((m.score - 14.0 / 16.0).abs() < 1e-9, "{}", m.score);
    }

    #[test]
    fn stalled_ego_makes_no_progress() {
        let frames = vec![vec![]; 151];
        let expert = drive(0.0, 0.0, 8.0, |_| 0.0, 151);
        let stalled = drive(0.0, 0.0, 0.0, |_| 0.0, 151);
        let m = eval(&stalled, &frames, &expert);
        assert!(m.expert_progress_m > 100.0);
        assert!(m.ego_progress_m.abs() < 1e-6);
        assert_eq!(m.ego_is_making_progress, 0.0);
        assert_eq!(m.ego_progress, 0.0);
        assert_eq!(m.score, 0.0);
        // Half the expert's progress: making progress, progress 0.5.
        let half = drive(0.0, 0.0, 4.0, |_| 0.0, 151);
        let m = eval(&half, &frames, &expert);
        assert_eq!(m.ego_is_making_progress, 1.0);
        assert!((m.ego_progress - 0.5).abs() < 0.01, "{}", m.ego_progress);
        // An expert that barely moves makes progress trivially 1.
        let m = eval(&stalled, &frames, &stalled);
        assert_eq!(m.ego_progress, 1.0);
        assert_eq!(m.ego_is_making_progress, 1.0);
    }

    #[test]
    fn speeding_and_wrong_way() {
        let frames = vec![vec![]; 151];
        let fast = drive(-40.0, 0.0, 15.0 + MAX_OVERSPEED, |_| 0.0, 151);
        let m = eval(&fast, &frames, &fast);
        assert!(
            m.speed_limit_compliance < 0.01,
            "{}",
            m.speed_limit_compliance
        );
        let half = drive(-40.0, 0.0, 15.0 + 0.5 * MAX_OVERSPEED, |_| 0.0, 151);
        assert!((eval(&half, &frames, &half).speed_limit_compliance - 0.5).abs() < 0.01);
        // Driving along the oncoming lane: 8 m per second against its direction.
        let wrong = drive(0.0, 3.5, 8.0, |_| 0.0, 151);
        let m = eval(&wrong, &frames, &wrong);
        assert!(m.max_wrong_way_m > 6.0);
        assert_eq!(m.driving_direction_compliance, 0.0);
    }

    #[test]
    fn ttc_ignores_a_stopped_ego_and_agents_behind() {
        let frames: Vec<Vec<AgentState>> = (0..151).map(|_| vec![car(3, 7.0, 0.0, 0.0)]).collect();
        let stopped = drive(0.0, 0.0, 0.0, |_| 0.0, 151);
        assert_eq!(
            eval(&stopped, &frames, &stopped).time_to_collision_within_bound,
            1.0
        );
        let behind: Vec<Vec<AgentState>> = (0..151)
            .map(|k| vec![car(3, -6.0 + 3.0 * k as f64 * DT, 0.0, 5.0)])
            .collect();
        let ego = drive(0.0, 0.0, 3.0, |_| 0.0, 151);
        assert_eq!(
            eval(&ego, &behind, &ego).time_to_collision_within_bound,
            1.0
        );
    }

    #[test]
    fn savgol_differentiates_a_parabola_exactly() {
        let y: Vec<f64> = (0..40)
            .map(|k| {
                let t = k as f64 * 0.1;
                3.0 * t * t - 2.0 * t + 1.0
            })
            .collect();
        let d1 = savgol(&y, 0.1, 15, 2, 1);
        let d2 = savgol(&y, 0.1, 15, 2, 2);
        for (k, (a, b)) in d1.iter().zip(&d2).enumerate() {
            let t = k as f64 * 0.1;
            assert!((a - (6.0 * t - 2.0)).abs() < 1e-9, "{k}: {a}");
            assert!((b - 6.0).abs() < 1e-9);
        }
    }
}
