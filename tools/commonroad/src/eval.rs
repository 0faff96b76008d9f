//! What a closed-loop run of a CommonRoad scene is judged by: collisions, drivable area,
//! progress along the route, comfort, time to collision, and the open-loop prediction error
//! of the network's surrounding-vehicle (SV) modes against the recorded futures.
//!
//! The functions are pure: they take the ticks a run recorded ([`Tick`]) and the scenario's
//! map, so they can be tested on made-up drives. The simulator's nuPlan metrics
//! (`vigil_sim::metrics`) need its own road network; here the CommonRoad lanelet map stands in
//! for it, and the thresholds (drivable margin, comfort bounds, TTC bound) are the simulator's,
//! so the numbers of both tools mean the same thing.

use glam::Vec2;
use serde::Serialize;
use vigil_interfaces::{AgentKind, HISTORY, HORIZON, MODES, ModelInput};
use vigil_metric::{ComfortExtremes, STOPPED_SPEED};
use vigil_model::Decoded;
use vigil_safety::Footprint;
use vigil_safety::ttc::{Track, constant_velocity, first_conflict};
use vigil_sim::geom::{Polyline, V2};

use crate::geom::point_polyline_distance;
use crate::map::{Map, Route};
use crate::scenario::{EgoShape, Scenario};
use crate::scene::{EgoState, ObstacleState, RecordedFuture};

/// The tick, seconds, in `f64` (the wire's `DT` is `f32`, and 0.1f32 is not 0.1).
pub const DT_S: f64 = vigil_interfaces::DT_NS as f64 / 1e9;
/// Steps of the constant-velocity projection of [`min_ttc`] (3 s at 0.1 s). nuPlan scores
/// TTC within 1 s only (pass if ≥ `vigil_metric::TTC_BOUND`); a longer window also
/// shows the near misses that never come within 1 s, and the pass/fail bound reads the same
/// off the minimum either way.
pub const TTC_STEPS: usize = 30;
/// A recorded future shorter than this many steps (1 s) is not used for prediction error:
/// an SV that leaves the recording right away would add near-zero errors at tiny horizons.
pub const MIN_FUTURE_STEPS: usize = 10;
/// Straight extension of the route path past its last lanelet, metres: an ego that drives
/// past the end of the route is still measured.
const ROUTE_EXTENSION: f64 = 50.0;

/// One tick of a closed-loop run: the ego and every road user recorded then.
#[derive(Debug, Clone, PartialEq)]
pub struct Tick {
    /// Scene time, nanoseconds.
    pub t_ns: i64,
    pub ego: EgoState,
    /// Recorded vehicles at this time, plus the scene's static obstacles (speed 0).
    pub others: Vec<ObstacleState>,
}

fn footprint(x: f64, y: f64, yaw: f64, length: f64, width: f64) -> Footprint {
    Footprint::new(
        Vec2::new(x as f32, y as f32),
        yaw as f32,
        length as f32,
        width as f32,
    )
}

fn ego_footprint(e: &EgoState, shape: &EgoShape) -> Footprint {
    footprint(e.x, e.y, e.yaw, shape.length, shape.width)
}

fn other_footprint(o: &ObstacleState) -> Footprint {
    footprint(o.x, o.y, o.yaw, o.length, o.width)
}

/// The scenario's static obstacles as road users standing still: the first shape's size,
/// placed by the obstacle's state (as the scene places them).
pub fn static_obstacles(scn: &Scenario) -> Vec<ObstacleState> {
    scn.file
        .static_obstacles
        .iter()
        .map(|o| {
            let f = crate::scene::static_footprint(o);
            ObstacleState {
                id: o.id,
                kind: AgentKind::Unknown,
                x: f.centre[0],
                y: f.centre[1],
                yaw: f.yaw,
                v: 0.0,
                length: f.length,
                width: f.width,
            }
        })
        .collect()
}

/// How a drive went, judged the same way for the closed loop's own run and for any
/// planner's solution file ([`crate::score`]).
#[derive(Debug, Clone, Serialize)]
pub struct Judged {
    pub goal_reached: bool,
    /// Seconds after the start at which the goal was reached.
    pub goal_reached_s: Option<f64>,
    pub collision: bool,
    pub at_fault_collision: bool,
    pub collisions: Vec<Contact>,
    pub offroad: Offroad,
    pub comfortable: bool,
    pub comfort: ComfortExtremes,
    pub min_ttc_s: Option<f64>,
}

/// Judges the ticks of a drive; `goal_reached_s` is when the goal was met, if it was.
pub fn judge(map: &Map, ticks: &[Tick], shape: &EgoShape, goal_reached_s: Option<f64>) -> Judged {
    let collisions = collisions(ticks, shape);
    let (comfortable, comfort) = comfort(ticks);
    Judged {
        goal_reached: goal_reached_s.is_some(),
        goal_reached_s,
        collision: !collisions.is_empty(),
        at_fault_collision: collisions.iter().any(|c| c.at_fault),
        collisions,
        offroad: offroad(map, ticks, shape),
        comfortable,
        comfort,
        min_ttc_s: min_ttc(ticks, shape),
    }
}

/// A first contact of the ego's footprint with another road user's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Contact {
    /// Tick index of the run (0 = the planning problem's initial state).
    pub tick: usize,
    /// CommonRoad obstacle id.
    pub with: u32,
    /// Whether the ego is to blame, as nuPlan judges it: not when the ego stands still, nor
    /// when the other one comes from behind (its centre more than a quarter of the ego's
    /// length behind the ego's, the rule of `vigil_safety::ttc::first_conflict`). Replayed
    /// vehicles do not react to the ego, so being rear-ended is common and says little.
    pub at_fault: bool,
}

/// Every new contact (an obstacle counts once while it stays in contact).
pub fn collisions(ticks: &[Tick], shape: &EgoShape) -> Vec<Contact> {
    let mut out = vec![];
    let mut touching: Vec<u32> = vec![];
    let mut now: Vec<u32> = vec![];
    for (k, t) in ticks.iter().enumerate() {
        let eb = ego_footprint(&t.ego, shape);
        let (fwd, _) = eb.axes();
        now.clear();
        for o in &t.others {
            let ob = other_footprint(o);
            if !eb.overlaps(&ob) {
                continue;
            }
            if !touching.contains(&o.id) {
                let behind = (ob.center - eb.center).dot(fwd) < -0.25 * shape.length as f32;
                let at_fault = t.ego.v >= STOPPED_SPEED && !behind;
                out.push(Contact {
                    tick: k,
                    with: o.id,
                    at_fault,
                });
            }
            now.push(o.id);
        }
        std::mem::swap(&mut touching, &mut now);
    }
    out
}

/// How far `p` lies outside every lanelet, metres (0 on a lanelet). The drivable area of a
/// CommonRoad scene is the union of its lanelets, so the distance to it is the smallest
/// distance to any lanelet's outline.
pub fn outside_lanelets(map: &Map, p: [f64; 2]) -> f64 {
    if map.lanes.iter().any(|l| l.contains(p)) {
        return 0.0;
    }
    map.lanes
        .iter()
        .filter(|l| l.outline.len() >= 2)
        .map(|l| {
            let closing = [l.outline[l.outline.len() - 1], l.outline[0]];
            point_polyline_distance(p, &l.outline).min(point_polyline_distance(p, &closing))
        })
        .fold(f64::INFINITY, f64::min)
}

/// Drivable-area compliance of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Offroad {
    /// Largest distance of a footprint corner outside the lanelets over the run, metres.
    pub max_m: f64,
    /// Ticks with a corner more than the margin outside.
    pub ticks: usize,
    /// `max_m` above the simulator's tolerance `vigil_metric::DRIVABLE_MARGIN`.
    pub offroad: bool,
}

/// The ego's footprint corners against the lanelet union, every tick.
pub fn offroad(map: &Map, ticks: &[Tick], shape: &EgoShape) -> Offroad {
    let margin = vigil_metric::DRIVABLE_MARGIN;
    let mut max_m: f64 = 0.0;
    let mut n = 0;
    for t in ticks {
        let worst = ego_footprint(&t.ego, shape)
            .corners()
            .iter()
            .map(|c| outside_lanelets(map, [c.x as f64, c.y as f64]))
            .fold(0.0, f64::max);
        max_m = max_m.max(worst);
        if worst > margin {
            n += 1;
        }
    }
    Offroad {
        max_m,
        ticks: n,
        offroad: max_m > margin,
    }
}

/// Minimum time to collision over the run, seconds (`None`: no conflict within
/// [`TTC_STEPS`]). As nuPlan does: ego and others projected at constant velocity; ticks where
/// the ego stands still, others already in contact and others coming from behind are skipped
/// (`vigil_safety::ttc::first_conflict`).
pub fn min_ttc(ticks: &[Tick], shape: &EgoShape) -> Option<f64> {
    let n = TTC_STEPS + 1;
    let mut exy = vec![[0.0f32; 2]; n];
    let mut oxy = vec![[0.0f32; 2]; n];
    let mut eyaw = vec![0.0f32; n];
    let mut oyaw = vec![0.0f32; n];
    let horizon = TTC_STEPS as f64 * DT_S;
    let mut best: Option<usize> = None;
    for t in ticks {
        let e = &t.ego;
        if e.v < STOPPED_SPEED {
            continue;
        }
        let eb = ego_footprint(e, shape);
        let epos = Vec2::new(e.x as f32, e.y as f32);
        constant_velocity(
            epos,
            Vec2::new(e.yaw.cos() as f32, e.yaw.sin() as f32) * e.v as f32,
            &mut exy,
        );
        eyaw.fill(e.yaw as f32);
        let ego = Track {
            xy: &exy,
            yaw: &eyaw,
            length: shape.length as f32,
            width: shape.width as f32,
        };
        for o in &t.others {
            let reach = (e.v + o.v.abs()) * horizon + shape.length + o.length;
            if (o.x - e.x).hypot(o.y - e.y) > reach || eb.overlaps(&other_footprint(o)) {
                continue;
            }
            let opos = Vec2::new(o.x as f32, o.y as f32);
            constant_velocity(
                opos,
                Vec2::new(o.yaw.cos() as f32, o.yaw.sin() as f32) * o.v as f32,
                &mut oxy,
            );
            oyaw.fill(o.yaw as f32);
            let other = Track {
                xy: &oxy,
                yaw: &oyaw,
                length: o.length as f32,
                width: o.width as f32,
            };
            if let Some(k) = first_conflict(&ego, &other, n, 0.0) {
                best = Some(best.map_or(k, |b| b.min(k)));
            }
        }
    }
    best.map(|k| k as f64 * DT_S)
}

/// The route as one path: the centre lines of its lanelets in order. Where the route changes
/// lane (the next lanelet is a neighbour, not a successor), the path leaves the current
/// lanelet halfway and joins the neighbour at its centre-line point nearest to there. The
/// path is extended [`ROUTE_EXTENSION`] m straight past its end.
pub fn route_path(map: &Map, route: &Route) -> Option<Polyline> {
    let mut pts: Vec<V2> = vec![];
    let mut joined_by_change = false;
    for (i, id) in route.lanes.iter().enumerate() {
        let lane = map.lane(*id)?;
        let c = &lane.centre;
        let change_next = route
            .lanes
            .get(i + 1)
            .is_some_and(|n| !lane.successors.contains(n));
        let first = match (joined_by_change, pts.last()) {
            (true, Some(&last)) => {
                let near = (0..c.len()).min_by(|&a, &b| {
                    V2::from(c[a])
                        .distance(last)
                        .total_cmp(&V2::from(c[b]).distance(last))
                })?;
                (near + 1).min(c.len() - 1)
            }
            _ => 0,
        };
        let last = if change_next {
            (c.len() / 2).max(first)
        } else {
            c.len() - 1
        };
        pts.extend(c[first..=last].iter().map(|&p| V2::from(p)));
        joined_by_change = change_next;
    }
    let mut clean: Vec<V2> = Vec::with_capacity(pts.len() + 1);
    for p in pts {
        if clean.last().is_none_or(|q: &V2| q.distance(p) > 0.01) {
            clean.push(p);
        }
    }
    if clean.len() < 2 {
        return None;
    }
    let (a, b) = (clean[clean.len() - 2], clean[clean.len() - 1]);
    clean.push(b + (b - a).normalize() * ROUTE_EXTENSION);
    Some(Polyline::new(clean))
}

/// How far the ego got.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Progress {
    /// Length of the driven path, metres.
    pub travelled_m: f64,
    /// Progress along the route path ([`route_path`]) from the start, metres.
    pub along_route_m: f64,
    /// Route-path distance from the start to the route's goal point (the goal shape's centre,
    /// or the goal lanelet's midpoint), metres.
    pub route_to_goal_m: f64,
    /// `along_route_m / route_to_goal_m` (not clamped: > 1 is past the goal point); `None`
    /// when the goal point is not ahead of the start.
    pub ratio: Option<f64>,
    /// Straight-line distance from the final ego position to the goal point, metres.
    pub final_goal_distance_m: f64,
}

/// Progress of the run.
///
/// CommonRoad planning problems carry no recorded ego drive to compare with (the NGSIM
/// benchmark removed the vehicle whose place the ego takes), so the yardstick is the route
/// itself: metres made along the route path, against the route distance from the start to the
/// goal point. The projection moves forward monotonically, like the simulator's
/// `ego_progress` (at most 5 m back, 30 m ahead per tick), so a path that passes near itself
/// cannot make the ego jump along it.
pub fn progress(map: &Map, route: &Route, ticks: &[Tick]) -> Progress {
    let travelled_m: f64 = ticks
        .windows(2)
        .map(|w| (w[1].ego.x - w[0].ego.x).hypot(w[1].ego.y - w[0].ego.y))
        .sum();
    let goal = V2::from(route.goal_point);
    let final_goal_distance_m = ticks
        .last()
        .map_or(f64::NAN, |t| V2::new(t.ego.x, t.ego.y).distance(goal));
    let Some(path) = route_path(map, route) else {
        return Progress {
            travelled_m,
            along_route_m: f64::NAN,
            route_to_goal_m: f64::NAN,
            ratio: None,
            final_goal_distance_m,
        };
    };
    let pos = |t: &Tick| V2::new(t.ego.x, t.ego.y);
    let s0 = ticks.first().map_or(0.0, |t| path.project(pos(t)).s);
    let mut s = s0;
    for t in ticks.iter().skip(1) {
        s = path.project_near(pos(t), s - 5.0, s + 30.0).s.max(s - 5.0);
    }
    let along_route_m = s - s0;
    let route_to_goal_m = path.project(goal).s - s0;
    let ratio = (route_to_goal_m > 0.5).then(|| along_route_m / route_to_goal_m);
    Progress {
        travelled_m,
        along_route_m,
        route_to_goal_m,
        ratio,
        final_goal_distance_m,
    }
}

/// Comfort of the driven states, exactly as the simulator scores it (nuPlan's
/// `ego_is_comfortable`: Savitzky–Golay derivatives against nuPlan's bounds).
pub fn comfort(ticks: &[Tick]) -> (bool, ComfortExtremes) {
    let states: Vec<EgoState> = ticks.iter().map(|t| t.ego).collect();
    vigil_metric::comfort(&states)
}

/// Error of one SV's predicted modes against its recorded future.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SvError {
    pub id: u32,
    /// Smallest over the modes of the mean displacement over the compared steps, metres.
    pub min_ade: f64,
    /// Smallest over the modes of the displacement at the last compared step, metres.
    pub min_fde: f64,
    /// Steps compared: the recorded future up to where the SV leaves the recording, at most
    /// `HORIZON`.
    pub steps: usize,
    /// The same displacements of a constant-velocity extrapolation of the SV's last two
    /// history positions (mean, and at the last step): the yardstick that tells a weak model
    /// from a wrong frame.
    pub cv_ade: f64,
    pub cv_fde: f64,
    /// The same for leaving the SV where it is now: the floor any predictor must beat (a
    /// network that learnt nothing, or reads a frame wrongly, lands near it).
    pub still_ade: f64,
}

/// minADE / minFDE over the `MODES` modes of every SV the network decoded (slots 1..), against
/// the recorded futures of the same scene time. An SV is compared over the steps its
/// recording continues (at least [`MIN_FUTURE_STEPS`]); one without a recorded future (or a
/// too short one) is left out.
pub fn sv_errors(input: &ModelInput, d: &Decoded, futures: &[RecordedFuture]) -> Vec<SvError> {
    let mut out = vec![];
    let mut path = [[0.0f32; 2]; HORIZON];
    for slot in 1..(input.num_agents as usize).min(vigil_interfaces::MODEL_AGENTS) {
        let id = input.agent_id[slot];
        let Some(f) = futures.iter().find(|f| f.id == id) else {
            continue;
        };
        let n =
            f.xy.iter()
                .take(HORIZON)
                .take_while(|p| p.is_some())
                .count();
        if n < MIN_FUTURE_STEPS {
            continue;
        }
        let truth = &f.xy[..n];
        let (mut min_ade, mut min_fde) = (f64::INFINITY, f64::INFINITY);
        for k in 0..MODES {
            d.scene_path(input, slot, k, &mut path);
            let (ade, fde) = displacement(&path[..n], truth);
            min_ade = min_ade.min(ade);
            min_fde = min_fde.min(fde);
        }
        // Constant velocity from the last two history steps (standing still without them).
        let h = &input.agent_xy[slot];
        let valid = &input.agent_valid[slot];
        let now = [
            h[HISTORY - 1][0] + input.origin[0],
            h[HISTORY - 1][1] + input.origin[1],
        ];
        let step = if valid[HISTORY - 2] > 0.0 {
            [
                h[HISTORY - 1][0] - h[HISTORY - 2][0],
                h[HISTORY - 1][1] - h[HISTORY - 2][1],
            ]
        } else {
            [0.0, 0.0]
        };
        for (t, p) in path.iter_mut().enumerate().take(n) {
            let j = (t + 1) as f32;
            *p = [now[0] + step[0] * j, now[1] + step[1] * j];
        }
        let (cv_ade, cv_fde) = displacement(&path[..n], truth);
        path[..n].fill(now);
        let (still_ade, _) = displacement(&path[..n], truth);
        out.push(SvError {
            id,
            min_ade,
            min_fde,
            steps: n,
            cv_ade,
            cv_fde,
            still_ade,
        });
    }
    out
}

/// Mean and final displacement of `pred` against `truth` (same length, every truth step
/// recorded).
fn displacement(pred: &[[f32; 2]], truth: &[Option<[f32; 2]>]) -> (f64, f64) {
    let mut sum = 0.0;
    let mut last = 0.0;
    for (p, g) in pred.iter().zip(truth) {
        let g = g.expect("only recorded steps are compared");
        last = ((p[0] - g[0]) as f64).hypot((p[1] - g[1]) as f64);
        sum += last;
    }
    (sum / pred.len().max(1) as f64, last)
}

/// Open-loop prediction error of a run: the mean over every (sampled scene time, SV) pair.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct PredictionError {
    /// Scene times sampled.
    pub samples: usize,
    /// (scene time, SV) pairs compared.
    pub pairs: usize,
    pub min_ade_m: Option<f64>,
    pub min_fde_m: Option<f64>,
    /// Mean compared horizon, seconds.
    pub mean_horizon_s: Option<f64>,
    /// The constant-velocity yardstick over the same pairs ([`SvError::cv_ade`]).
    pub cv_ade_m: Option<f64>,
    pub cv_fde_m: Option<f64>,
    /// Leaving every SV where it is, over the same pairs ([`SvError::still_ade`]).
    pub still_ade_m: Option<f64>,
    #[serde(skip)]
    sums: [f64; 5],
    #[serde(skip)]
    sum_steps: usize,
}

impl PredictionError {
    /// Add one sampled scene time's SV errors.
    pub fn add(&mut self, errors: &[SvError]) {
        self.samples += 1;
        for e in errors {
            self.pairs += 1;
            for (s, v) in
                self.sums
                    .iter_mut()
                    .zip([e.min_ade, e.min_fde, e.cv_ade, e.cv_fde, e.still_ade])
            {
                *s += v;
            }
            self.sum_steps += e.steps;
        }
        self.update();
    }

    /// Pools another run's pairs into this one (a mean over all pairs of both).
    pub fn merge(&mut self, other: &PredictionError) {
        self.samples += other.samples;
        self.pairs += other.pairs;
        for (s, o) in self.sums.iter_mut().zip(other.sums) {
            *s += o;
        }
        self.sum_steps += other.sum_steps;
        self.update();
    }

    fn update(&mut self) {
        if self.pairs > 0 {
            let n = self.pairs as f64;
            self.min_ade_m = Some(self.sums[0] / n);
            self.min_fde_m = Some(self.sums[1] / n);
            self.cv_ade_m = Some(self.sums[2] / n);
            self.cv_fde_m = Some(self.sums[3] / n);
            self.still_ade_m = Some(self.sums[4] / n);
            self.mean_horizon_s = Some(self.sum_steps as f64 / n * DT_S);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use vigil_interfaces::boxed_zeroed;

    const SHAPE: EgoShape = EgoShape {
        length: 4.5,
        width: 1.8,
        wheelbase: 2.6,
        rear_axle: 1.4,
        max_steer: 0.9,
        max_steer_rate: 0.4,
        power_limit: 55.0,
        max_accel: 11.5,
    };

    /// Two lanelets 50 m long and 4 m wide along +x (1 → 2), and lanelet 3 left of 1.
    fn scenario() -> Scenario {
        let lanelet = |id: u32, x0: f64, x1: f64, y: f64, extra: &str| {
            format!(
                r#"<lanelet id="{id}"><leftBound><point><x>{x0}</x><y>{}</y></point><point><x>{x1}</x><y>{}</y></point></leftBound>
                <rightBound><point><x>{x0}</x><y>{}</y></point><point><x>{x1}</x><y>{}</y></point></rightBound>{extra}<laneletType>urban</laneletType></lanelet>"#,
                y + 2.0,
                y + 2.0,
                y - 2.0,
                y - 2.0
            )
        };
        let xml = format!(
            r#"<commonRoad commonRoadVersion="2020a" benchmarkID="E" timeStepSize="0.1">{}{}{}
            <planningProblem id="9"><initialState><position><point><x>5</x><y>0</y></point></position><velocity><exact>5</exact></velocity><orientation><exact>0</exact></orientation><time><exact>0</exact></time></initialState>
            <goalState><position><rectangle><length>4</length><width>2</width><orientation>0</orientation><center><x>80</x><y>0</y></center></rectangle></position><time><intervalStart>10</intervalStart><intervalEnd>90</intervalEnd></time></goalState></planningProblem>
            </commonRoad>"#,
            lanelet(
                1,
                0.0,
                50.0,
                0.0,
                r#"<successor ref="2"/><adjacentLeft ref="3" drivingDir="same"/>"#
            ),
            lanelet(2, 50.0, 100.0, 0.0, r#"<predecessor ref="1"/>"#),
            lanelet(
                3,
                0.0,
                50.0,
                4.0,
                r#"<adjacentRight ref="1" drivingDir="same"/>"#
            ),
        );
        Scenario::parse(&xml).unwrap()
    }

    fn ego(x: f64, y: f64, v: f64) -> EgoState {
        EgoState {
            x,
            y,
            yaw: 0.0,
            v,
            a: 0.0,
            steer: 0.0,
        }
    }

    fn car(id: u32, x: f64, y: f64, v: f64) -> ObstacleState {
        ObstacleState {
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

    /// The ego along y = `y` at `v` from x = 5 for `n` ticks, with `others(k)` around it.
    fn drive(y: f64, v: f64, n: usize, others: impl Fn(usize) -> Vec<ObstacleState>) -> Vec<Tick> {
        (0..n)
            .map(|k| Tick {
                t_ns: k as i64 * 100_000_000,
                ego: ego(5.0 + v * 0.1 * k as f64, y, v),
                others: others(k),
            })
            .collect()
    }

    #[test]
    fn running_into_a_slower_car_is_one_at_fault_contact() {
        let ticks = drive(0.0, 10.0, 60, |k| {
            vec![
                car(7, 25.0 + 0.4 * k as f64, 0.0, 4.0),
                car(8, 25.0, 4.0, 0.0),
            ]
        });
        let c = collisions(&ticks, &SHAPE);
        assert_eq!(c.len(), 1, "{c:?}");
        assert_eq!(c[0].with, 7);
        assert!(c[0].at_fault);
        // Centres 4.5 m apart first at 5 + k = 25 + 0.4k − … : gap 20 − 0.6k ≤ 4.5 → k = 26.
        assert_eq!(c[0].tick, 26);
        let ttc = min_ttc(&ticks, &SHAPE).unwrap();
        assert!(
            ttc < 0.1 + 1e-9,
            "the tick before contact is within a step: {ttc}"
        );
    }

    #[test]
    fn being_rear_ended_is_not_at_fault_and_ttc_ignores_followers() {
        let ticks = drive(0.0, 3.0, 60, |k| {
            vec![car(5, -10.0 + 1.2 * k as f64, 0.0, 12.0)]
        });
        let c = collisions(&ticks, &SHAPE);
        assert_eq!(c.len(), 1, "{c:?}");
        assert!(!c[0].at_fault);
        assert_eq!(min_ttc(&ticks, &SHAPE), None);
        // Head-on at 20 m/s closing from 30 m: TTC (30 − 4.5) / 20 = 1.275 → the 1.3 s step.
        let ticks = vec![Tick {
            t_ns: 0,
            ego: ego(0.0, 0.0, 10.0),
            others: vec![ObstacleState {
                yaw: std::f64::consts::PI,
                ..car(1, 30.0, 0.0, 10.0)
            }],
        }];
        assert!((min_ttc(&ticks, &SHAPE).unwrap() - 1.3).abs() < 1e-6);
    }

    #[test]
    fn offroad_measures_corners_outside_the_lanelet_union() {
        let scn = scenario();
        // Lanelets 1 and 3 together span y ∈ [−2, 6]: the ego centred at y = 4 is inside.
        let on = drive(4.0, 5.0, 20, |_| vec![]);
        let r = offroad(&scn.map, &on, &SHAPE);
        assert_eq!((r.max_m, r.ticks, r.offroad), (0.0, 0, false));
        // Centred at y = −1.6: right corners at −2.5, 0.5 m out.
        let out = drive(-1.6, 5.0, 20, |_| vec![]);
        let r = offroad(&scn.map, &out, &SHAPE);
        assert!((r.max_m - 0.5).abs() < 1e-5, "{r:?}");
        assert!(r.offroad && r.ticks == 20);
        assert!((outside_lanelets(&scn.map, [50.0, -3.0]) - 1.0).abs() < 1e-9);
        assert!(
            (outside_lanelets(&scn.map, [-2.0, 0.0]) - 2.0).abs() < 1e-9,
            "beyond the closing edge"
        );
    }

    #[test]
    fn progress_follows_the_route_with_a_lane_change() {
        let scn = scenario();
        let task = scn.first_task().unwrap();
        let ticks = drive(0.0, 10.0, 51, |_| vec![]);
        let p = progress(&scn.map, &task.route, &ticks);
        assert!((p.travelled_m - 50.0).abs() < 1e-9);
        assert!((p.along_route_m - 50.0).abs() < 1e-6, "{p:?}");
        assert!((p.route_to_goal_m - 75.0).abs() < 1e-6, "{p:?}");
        assert!((p.ratio.unwrap() - 50.0 / 75.0).abs() < 1e-6);
        assert!((p.final_goal_distance_m - 25.0).abs() < 1e-9);
        // A route that starts on lanelet 3 and changes to 1 halfway: 3 → 1 → 2.
        let route = Route {
            lanes: vec![3, 1, 2],
            cost: 0.0,
            goal: 0,
            goal_point: [80.0, 0.0],
        };
        let path = route_path(&scn.map, &route).unwrap();
        let pts = path.points();
        assert_eq!(pts[0], V2::new(0.0, 4.0));
        assert!(
            pts.iter().any(|p| p.y == 4.0 && p.x == 25.0),
            "leaves lanelet 3 halfway"
        );
        assert!(
            pts.iter().all(|p| p.y == 0.0 || p.x <= 25.0),
            "then stays on 1 and 2"
        );
        assert!(
            (path.length() - (25.0 + (4f64.hypot(2.5)) + 72.5 + ROUTE_EXTENSION)).abs() < 1e-6,
            "{}",
            path.length()
        );
    }

    #[test]
    fn comfort_of_a_steady_drive_is_fine() {
        let (ok, ex) = comfort(&drive(0.0, 10.0, 40, |_| vec![]));
        assert!(ok, "{ex:?}");
        assert!(ex.max_abs_jerk < 1e-6 && ex.max_abs_yaw_rate < 1e-6);
    }

    #[test]
    fn min_ade_and_fde_take_the_best_mode() {
        let mut input: Box<ModelInput> = boxed_zeroed();
        input.num_agents = 3;
        input.origin = [100.0, 50.0];
        input.agent_id[1] = 11;
        input.agent_id[2] = 12;
        // SV 11 at scene (110, 50) heading +y: its frame's x axis is the scene's +y.
        input.agent_xy[1][HISTORY - 1] = [10.0, 0.0];
        input.agent_yaw[1] = std::f32::consts::FRAC_PI_2;
        let mut d = Decoded::boxed();
        for t in 0..HORIZON {
            for k in 0..MODES {
                // Mode k drives straight at 1 m/step with lateral offset k metres (to the right).
                d.loc[1][k][t] = [(t + 1) as f32, -(k as f32)];
            }
        }
        // The truth: straight up at 1 m/step, with 0.5 m to the right, for 20 steps.
        let truth = RecordedFuture {
            id: 11,
            xy: (0..HORIZON)
                .map(|t| (t < 20).then(|| [110.5, 50.0 + (t + 1) as f32]))
                .collect(),
        };
        // SV 12's future is too short to count; SV 99 is not in the scene.
        let short = RecordedFuture {
            id: 12,
            xy: (0..HORIZON)
                .map(|t| (t < 5).then_some([0.0, 0.0]))
                .collect(),
        };
        let other = RecordedFuture {
            id: 99,
            xy: vec![Some([0.0, 0.0]); HORIZON],
        };
        let e = sv_errors(&input, &d, &[other, short, truth.clone()]);
        assert_eq!(e.len(), 1, "{e:?}");
        assert_eq!((e[0].id, e[0].steps), (11, 20));
        assert!(
            (e[0].min_ade - 0.5).abs() < 1e-5 && (e[0].min_fde - 0.5).abs() < 1e-5,
            "{e:?}"
        );
        // No earlier history: constant velocity stands still, 0.5 m right and t + 1 m behind.
        assert!((e[0].cv_fde - 0.5f64.hypot(20.0)).abs() < 1e-4, "{e:?}");
        // With the step before: 1 m per step up, 0.5 m left of the truth all along.
        input.agent_valid[1][HISTORY - 2] = 1.0;
        input.agent_xy[1][HISTORY - 2] = [10.0, -1.0];
        let e = sv_errors(&input, &d, std::slice::from_ref(&truth));
        assert!(
            (e[0].cv_ade - 0.5).abs() < 1e-5 && (e[0].cv_fde - 0.5).abs() < 1e-5,
            "{e:?}"
        );
        let mut acc = PredictionError::default();
        acc.add(&e);
        acc.add(&[]);
        assert_eq!((acc.samples, acc.pairs), (2, 1));
        assert!((acc.mean_horizon_s.unwrap() - 2.0).abs() < 1e-6);
    }
}
