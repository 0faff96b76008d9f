//! The lanelet network as vigil needs it: centre lines with half-widths, the successor and
//! neighbour graph, a route for a planning problem, and the goal test.
//!
//! A CommonRoad lanelet is two bounds with the same number of points; its centre line is the
//! mid-points of corresponding points. The network sees lane points about [`POINT_SPACING`]
//! apart (the simulator's spacing), so centre lines are resampled by arc length, and each
//! sample's half-width is half the distance between the bounds interpolated at the same place.

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};

use thiserror::Error;
use vigil_interfaces::LaneKind;

use crate::geom::*;
use crate::model::*;

/// Target spacing of resampled centre-line points, metres.
pub const POINT_SPACING: f64 = 2.5;
/// Most centre-line points of one lanelet (10 km at `POINT_SPACING`); a longer lanelet is
/// sampled more coarsely rather than without bound.
pub const MAX_SAMPLES: usize = 4096;
/// Cost of a lane change in the route search, metres of driving: enough that a route keeps to
/// its lane where it can, small against the length of a lanelet.
pub const LANE_CHANGE_COST: f64 = 10.0;
/// A start position outside every lanelet is snapped to a lanelet whose centre line is at
/// most this far, metres (recorded starts can sit a little off the mapped lanes).
pub const START_SNAP: f64 = 5.0;
/// A start lanelet's direction must be within this of the vehicle's heading, radians (45°).
pub const START_HEADING: f64 = std::f64::consts::FRAC_PI_4;

/// A lanelet prepared for scenes and routing.
#[derive(Debug, Clone, PartialEq)]
pub struct Lane {
    pub id: u32,
    /// Resampled centre line in the direction of travel, at most `POINT_SPACING` apart.
    pub centre: Vec<P2>,
    /// Half the lanelet's width at each centre point, metres.
    pub half_width: Vec<f64>,
    /// Arc length of each centre point, metres.
    pub s: Vec<f64>,
    pub length: f64,
    /// The lanelet's area: left bound, then right bound reversed.
    pub outline: Vec<P2>,
    pub successors: Vec<u32>,
    pub predecessors: Vec<u32>,
    pub left: Option<Adjacent>,
    pub right: Option<Adjacent>,
    /// Its own signs' limit, else the one inherited from its predecessors, m/s.
    pub speed_limit: Option<f64>,
    pub stop_line: bool,
    pub traffic_light: Option<u32>,
    /// Inside an intersection (a successor of some intersection incoming).
    pub intersection: bool,
    pub kind: LaneKind,
    /// Bounding box of the outline: min x, min y, max x, max y.
    pub bbox: [f64; 4],
}

impl Lane {
    fn build(l: &Lanelet, intersection: bool) -> Self {
        let (lb, rb) = (&l.left.points, &l.right.points);
        let n = lb.len().min(rb.len());
        let raw: Vec<P2> = (0..n).map(|i| mid(lb[i], rb[i])).collect();
        let s_raw = arc_lengths(&raw);
        let length = s_raw.last().copied().unwrap_or(0.0);
        let segs = ((length / POINT_SPACING).ceil() as usize).clamp(1, MAX_SAMPLES - 1);
        let (mut centre, mut half_width, mut s) = (vec![], vec![], vec![]);
        for k in 0..=segs {
            let at = length * k as f64 / segs as f64;
            let (i, f) = locate(&s_raw, at);
            let j = (i + 1).min(n.saturating_sub(1));
            let (pl, pr) = (lerp(lb[i], lb[j], f), lerp(rb[i], rb[j], f));
            centre.push(mid(pl, pr));
            half_width.push(0.5 * dist(pl, pr));
            s.push(at);
        }
        let mut outline: Vec<P2> = lb.clone();
        outline.extend(rb.iter().rev());
        let mut bbox = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for p in &outline {
            bbox = [
                bbox[0].min(p[0]),
                bbox[1].min(p[1]),
                bbox[2].max(p[0]),
                bbox[3].max(p[1]),
            ];
        }
        let kind = if l.types.contains(&LaneletType::Crosswalk) {
            LaneKind::Crosswalk
        } else {
            LaneKind::Lane
        };
        Lane {
            id: l.id,
            centre,
            half_width,
            s,
            length,
            outline,
            successors: l.successors.clone(),
            predecessors: l.predecessors.clone(),
            left: l.adjacent_left,
            right: l.adjacent_right,
            speed_limit: l.speed_limit,
            stop_line: l.stop_line.is_some(),
            traffic_light: l
                .traffic_lights
                .first()
                .copied()
                .or(l.stop_line.as_ref().and_then(|s| s.traffic_light)),
            intersection,
            kind,
            bbox,
        }
    }

    /// Whether `p` lies on the lanelet.
    pub fn contains(&self, p: P2) -> bool {
        p[0] >= self.bbox[0]
            && p[0] <= self.bbox[2]
            && p[1] >= self.bbox[1]
            && p[1] <= self.bbox[3]
            && point_in_polygon(p, &self.outline)
    }

    /// Distance from `p` to the centre line, metres.
    pub fn distance(&self, p: P2) -> f64 {
        point_polyline_distance(p, &self.centre)
    }

    /// Direction of travel at the centre-line segment nearest to `p`, radians.
    pub fn heading_near(&self, p: P2) -> f64 {
        let best = self
            .centre
            .windows(2)
            .enumerate()
            .map(|(i, w)| (point_segment_distance(p, w[0], w[1]), i))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        match best {
            Some((_, i)) => {
                let d = sub(self.centre[i + 1], self.centre[i]);
                d[1].atan2(d[0])
            }
            None => 0.0,
        }
    }

    /// The centre-line point halfway along the lanelet.
    pub fn midpoint(&self) -> P2 {
        let (i, f) = locate(&self.s, 0.5 * self.length);
        let j = (i + 1).min(self.centre.len().saturating_sub(1));
        lerp(self.centre[i], self.centre[j], f)
    }
}

/// How far beside every lanelet a goal region may lie and still be routed to (the nearest
/// lanelet), metres.
pub const GOAL_SNAP: f64 = 5.0;

/// How far a route follows the road when the goal has no position, metres.
pub const FOLLOW_ROAD_M: f64 = 1000.0;

/// Why no route was found.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum RouteError {
    #[error("the file has no planning problem")]
    NoPlanningProblem,
    #[error("the file has no planning problem {problem}")]
    UnknownProblem { problem: u32 },
    #[error(
        "planning problem {problem}: the initial position ({x:.2}, {y:.2}) is on no lanelet (none within {START_SNAP} m)"
    )]
    StartOffMap { problem: u32, x: f64, y: f64 },
    #[error(
        "planning problem {problem}: the goal region touches no lanelet and none is within {GOAL_SNAP} m"
    )]
    GoalOffMap { problem: u32 },
    #[error(
        "planning problem {problem}: no goal lanelet {goals:?} can be reached from start lanelet(s) {starts:?} along successors and same-direction neighbours"
    )]
    Unreachable {
        problem: u32,
        starts: Vec<u32>,
        goals: Vec<u32>,
    },
}

/// A route: lanelet ids in driving order, from a start lanelet to a goal lanelet.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    pub lanes: Vec<u32>,
    /// Driving length of the search (lanelet lengths plus lane-change costs), metres.
    pub cost: f64,
    /// Index of the goal state the route leads to.
    pub goal: usize,
    /// A point of that goal region on the route's last lanelet: what the scene's `goal` is.
    pub goal_point: P2,
}

/// A state to test against a goal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalProbe {
    pub position: P2,
    pub orientation: f64,
    pub velocity: f64,
    pub step: u32,
}

/// Which constraints of one goal state a probe meets (absent constraints are met).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GoalCheck {
    pub goal: usize,
    pub position: bool,
    pub time: bool,
    pub orientation: bool,
    pub velocity: bool,
}

impl GoalCheck {
    pub fn reached(&self) -> bool {
        self.position && self.time && self.orientation && self.velocity
    }
}

/// The lanelet network.
#[derive(Debug, Clone, PartialEq)]
pub struct Map {
    pub lanes: Vec<Lane>,
    index: HashMap<u32, usize>,
}

#[derive(PartialEq)]
struct Open(f64, u32);
impl Eq for Open {}
impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Open {
    // Min-heap on cost, then on id for determinism.
    fn cmp(&self, other: &Self) -> Ordering {
        other.0.total_cmp(&self.0).then(other.1.cmp(&self.1))
    }
}

impl Map {
    /// Builds the map of a file that [`crate::xml::read`] accepted (so every reference resolves).
    pub fn new(file: &CommonRoad) -> Self {
        let inner: std::collections::HashSet<u32> = file
            .intersections
            .iter()
            .flat_map(|i| i.inner_lanelets())
            .collect();
        let lanes: Vec<Lane> = file
            .lanelets
            .iter()
            .map(|l| Lane::build(l, inner.contains(&l.id)))
            .collect();
        let index = lanes.iter().enumerate().map(|(i, l)| (l.id, i)).collect();
        let mut map = Map { lanes, index };
        map.inherit_speed_limits();
        map
    }

    /// A speed-limit sign holds until the next one: lanelets without a sign of their own take
    /// the lowest limit of their predecessors, repeated until nothing changes.
    fn inherit_speed_limits(&mut self) {
        for _ in 0..self.lanes.len() {
            let mut changed = false;
            for i in 0..self.lanes.len() {
                if self.lanes[i].speed_limit.is_some() {
                    continue;
                }
                let inherited = self.lanes[i]
                    .predecessors
                    .iter()
                    .filter_map(|p| self.lane(*p).and_then(|l| l.speed_limit))
                    .reduce(f64::min);
                if inherited.is_some() {
                    self.lanes[i].speed_limit = inherited;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
    }

    pub fn lane(&self, id: u32) -> Option<&Lane> {
        self.index.get(&id).map(|&i| &self.lanes[i])
    }

    /// Ids of the lanelets that contain `p`.
    pub fn lanes_at(&self, p: P2) -> Vec<u32> {
        self.lanes
            .iter()
            .filter(|l| l.contains(p))
            .map(|l| l.id)
            .collect()
    }

    /// The lanelets a vehicle at `p` heading `yaw` is on: those containing `p` whose direction
    /// is within [`START_HEADING`] of `yaw` (all containing ones if none is), else the nearest
    /// within [`START_SNAP`]. (At Peachtree Street the start lies where two lanelets fork and
    /// a crossing lanelet 86° off overlaps them: a 90° test would keep the crossing one.)
    pub fn lanes_for(&self, p: P2, yaw: f64) -> Vec<u32> {
        let inside: Vec<&Lane> = self.lanes.iter().filter(|l| l.contains(p)).collect();
        let aligned: Vec<u32> = inside
            .iter()
            .filter(|l| wrap(l.heading_near(p) - yaw).abs() < START_HEADING)
            .map(|l| l.id)
            .collect();
        if !aligned.is_empty() {
            return aligned;
        }
        if !inside.is_empty() {
            return inside.iter().map(|l| l.id).collect();
        }
        self.lanes
            .iter()
            .map(|l| (l.distance(p), l.id))
            .filter(|(d, _)| *d <= START_SNAP)
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, id)| vec![id])
            .unwrap_or_default()
    }

    /// The lanelets a goal state's position region touches.
    pub fn goal_lanes(&self, goal: &GoalState) -> Vec<u32> {
        match &goal.position {
            None => vec![],
            Some(GoalPosition::Lanelets(ids)) => ids
                .iter()
                .copied()
                .filter(|id| self.lane(*id).is_some())
                .collect(),
            Some(GoalPosition::Shapes(shapes)) => {
                let polys: Vec<Vec<P2>> = shapes.iter().map(Shape::polygon).collect();
                self.lanes
                    .iter()
                    .filter(|l| polys.iter().any(|p| polygons_intersect(&l.outline, p)))
                    .map(|l| l.id)
                    .collect()
            }
        }
    }

    /// Whether `p` lies in a goal state's position region (true when it has none).
    pub fn in_goal_position(&self, goal: &GoalState, p: P2) -> bool {
        match &goal.position {
            None => true,
            Some(GoalPosition::Lanelets(ids)) => ids
                .iter()
                .any(|id| self.lane(*id).is_some_and(|l| l.contains(p))),
            Some(GoalPosition::Shapes(shapes)) => shapes.iter().any(|s| s.contains(p)),
        }
    }

    /// A representative point of a goal state's region: the first shape's centre, or the
    /// midpoint of the first goal lanelet's centre line.
    pub fn goal_centre(&self, goal: &GoalState) -> Option<P2> {
        match &goal.position {
            None => None,
            Some(GoalPosition::Shapes(shapes)) => shapes.first().map(Shape::center),
            Some(GoalPosition::Lanelets(ids)) => {
                ids.iter().find_map(|id| self.lane(*id)).map(Lane::midpoint)
            }
        }
    }

    /// Checks `probe` against every goal state of `problem`.
    pub fn goal_checks(&self, problem: &PlanningProblem, probe: &GoalProbe) -> Vec<GoalCheck> {
        problem
            .goals
            .iter()
            .enumerate()
            .map(|(k, g)| GoalCheck {
                goal: k,
                position: self.in_goal_position(g, probe.position),
                time: g.time.contains(probe.step),
                orientation: g
                    .orientation
                    .is_none_or(|o| o.contains_angle(probe.orientation)),
                velocity: g.velocity.is_none_or(|v| v.contains(probe.velocity)),
            })
            .collect()
    }

    /// Whether `probe` meets every constraint of at least one goal state.
    pub fn goal_reached(&self, problem: &PlanningProblem, probe: &GoalProbe) -> bool {
        self.goal_checks(problem, probe)
            .iter()
            .any(GoalCheck::reached)
    }

    /// The cheapest route from the lanelet(s) of the problem's initial state to a lanelet
    /// touching one of its goal regions: Dijkstra over successors (cost: the length of the
    /// lanelet left behind) and same-direction neighbours (cost: [`LANE_CHANGE_COST`]).
    pub fn route(&self, problem: &PlanningProblem) -> Result<Route, RouteError> {
        let pid = problem.id;
        let start_pos = problem.initial.position;
        let starts = self.lanes_for(start_pos, problem.initial.orientation);
        if starts.is_empty() {
            return Err(RouteError::StartOffMap {
                problem: pid,
                x: start_pos[0],
                y: start_pos[1],
            });
        }
        if problem.goals.iter().all(|g| g.position.is_none()) {
            // A goal of time (and speed, heading) only: keep to the road. CommonRoad's
            // SUMO-made scenes and some NGSIM ones pose this "survive until" task.
            let lanes = self.follow_road(starts[0]);
            let last = self.lane(*lanes.last().expect("starts at a lanelet"));
            let goal_point = last
                .and_then(|l| l.centre.last().copied())
                .unwrap_or(start_pos);
            return Ok(Route {
                cost: lanes
                    .iter()
                    .filter_map(|&id| self.lane(id))
                    .map(|l| l.length)
                    .sum(),
                lanes,
                goal: 0,
                goal_point,
            });
        }
        // Goal lanelet id → the first goal state it belongs to.
        let mut goal_of: HashMap<u32, usize> = HashMap::new();
        for (k, g) in problem.goals.iter().enumerate() {
            for id in self.goal_lanes(g) {
                goal_of.entry(id).or_insert(k);
            }
        }
        if goal_of.is_empty() {
            // A goal region just beside the road (a recorded vehicle that ended in a
            // driveway): route to the nearest lanelet within GOAL_SNAP of its centre.
            for (k, g) in problem.goals.iter().enumerate() {
                let Some(GoalPosition::Shapes(shapes)) = &g.position else {
                    continue;
                };
                let c = shapes.first().map(Shape::center);
                let near = c.and_then(|c| {
                    self.lanes
                        .iter()
                        .map(|l| (l.distance(c), l.id))
                        .filter(|(d, _)| *d <= GOAL_SNAP)
                        .min_by(|a, b| a.0.total_cmp(&b.0))
                });
                if let Some((_, id)) = near {
                    goal_of.entry(id).or_insert(k);
                }
            }
        }
        if goal_of.is_empty() {
            return Err(RouteError::GoalOffMap { problem: pid });
        }
        let mut best: HashMap<u32, f64> = HashMap::new();
        let mut prev: HashMap<u32, u32> = HashMap::new();
        let mut open = BinaryHeap::new();
        for &s in &starts {
            best.insert(s, 0.0);
            open.push(Open(0.0, s));
        }
        while let Some(Open(cost, id)) = open.pop() {
            if best.get(&id).is_some_and(|&b| cost > b) {
                continue;
            }
            if let Some(&goal) = goal_of.get(&id) {
                let mut lanes = vec![id];
                let mut cur = id;
                while let Some(&p) = prev.get(&cur) {
                    lanes.push(p);
                    cur = p;
                }
                lanes.reverse();
                let goal_point = self.goal_point(&problem.goals[goal], id);
                return Ok(Route {
                    lanes,
                    cost,
                    goal,
                    goal_point,
                });
            }
            let Some(lane) = self.lane(id) else { continue };
            let steps = lane.successors.iter().map(|&n| (n, lane.length)).chain(
                [lane.left, lane.right]
                    .into_iter()
                    .flatten()
                    .filter(|a| a.same_direction)
                    .map(|a| (a.id, LANE_CHANGE_COST)),
            );
            for (next, c) in steps {
                let nc = cost + c;
                if self.lane(next).is_some() && best.get(&next).is_none_or(|&b| nc < b) {
                    best.insert(next, nc);
                    prev.insert(next, id);
                    open.push(Open(nc, next));
                }
            }
        }
        let mut goals: Vec<u32> = goal_of.keys().copied().collect();
        goals.sort_unstable();
        Err(RouteError::Unreachable {
            problem: pid,
            starts,
            goals,
        })
    }

    /// The road ahead of lanelet `start`: successors followed, each time the one that goes on
    /// most nearly straight, up to [`FOLLOW_ROAD_M`] or a lanelet with none (or one seen
    /// before).
    fn follow_road(&self, start: u32) -> Vec<u32> {
        let heading = |a: P2, b: P2| (b[1] - a[1]).atan2(b[0] - a[0]);
        let mut lanes = vec![start];
        let mut length = 0.0;
        while let Some(l) = self.lane(*lanes.last().expect("non-empty")) {
            length += l.length;
            let n = l.centre.len();
            if length >= FOLLOW_ROAD_M || n < 2 {
                break;
            }
            let end = heading(l.centre[n - 2], l.centre[n - 1]);
            let next = l
                .successors
                .iter()
                .filter_map(|&id| self.lane(id))
                .filter(|s| s.centre.len() >= 2 && !lanes.contains(&s.id))
                .min_by(|a, b| {
                    let turn = |s: &Lane| wrap(heading(s.centre[0], s.centre[1]) - end).abs();
                    turn(a).total_cmp(&turn(b))
                });
            match next {
                Some(s) => lanes.push(s.id),
                None => break,
            }
        }
        lanes
    }

    /// A point of `goal`'s region on lanelet `lane`: the centre of a shape touching it (or of
    /// the first shape), or the lanelet's midpoint for lanelet goals.
    fn goal_point(&self, goal: &GoalState, lane: u32) -> P2 {
        let l = self.lane(lane);
        match &goal.position {
            Some(GoalPosition::Shapes(shapes)) => shapes
                .iter()
                .find(|s| l.is_some_and(|l| polygons_intersect(&l.outline, &s.polygon())))
                .or(shapes.first())
                .map(Shape::center)
                .unwrap_or([0.0, 0.0]),
            _ => l.map(Lane::midpoint).unwrap_or([0.0, 0.0]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::xml::read;

    /// Three 4 m wide lanelets pinched to 3 m halfway: 1 → 2 straight on, 3 left of 1 (same
    /// direction), a 30 m/s sign on 1.
    fn file() -> CommonRoad {
        let lanelet = |id: u32, x0: f64, x1: f64, y: f64, extra: &str| {
            format!(
                r#"<lanelet id="{id}"><leftBound><point><x>{x0}</x><y>{}</y></point><point><x>{}</x><y>{}</y></point><point><x>{x1}</x><y>{}</y></point></leftBound>
                <rightBound><point><x>{x0}</x><y>{}</y></point><point><x>{}</x><y>{}</y></point><point><x>{x1}</x><y>{}</y></point></rightBound>{extra}<laneletType>urban</laneletType></lanelet>"#,
                y + 2.0,
                0.5 * (x0 + x1),
                y + 1.5,
                y + 2.0,
                y - 2.0,
                0.5 * (x0 + x1),
                y - 1.5,
                y - 2.0
            )
        };
        let xml = format!(
            r#"<commonRoad commonRoadVersion="2020a" benchmarkID="M" timeStepSize="0.1">
            {}{}{}
            <trafficSign id="9"><trafficSignElement><trafficSignID>274</trafficSignID><additionalValue>30</additionalValue></trafficSignElement></trafficSign>
            <planningProblem id="50"><initialState><position><point><x>5</x><y>4</y></point></position><velocity><exact>5</exact></velocity><orientation><exact>0</exact></orientation><time><exact>0</exact></time></initialState>
            <goalState><position><rectangle><length>4</length><width>2</width><orientation>0</orientation><center><x>80</x><y>0</y></center></rectangle></position><time><intervalStart>10</intervalStart><intervalEnd>20</intervalEnd></time><velocity><intervalStart>0</intervalStart><intervalEnd>3</intervalEnd></velocity></goalState></planningProblem>
            </commonRoad>"#,
            lanelet(
                1,
                0.0,
                50.0,
                0.0,
                r#"<successor ref="2"/><adjacentLeft ref="3" drivingDir="same"/><trafficSignRef ref="9"/>"#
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
        read(&xml).unwrap()
    }

    #[test]
    fn centre_lines_are_resampled_with_half_widths() {
        let map = Map::new(&file());
        let l = map.lane(1).unwrap();
        assert!((l.length - 50.0).abs() < 1e-9);
        assert_eq!(l.centre.len(), 21, "50 m at 2.5 m");
        for w in l.centre.windows(2) {
            assert!((dist(w[0], w[1]) - 2.5).abs() < 1e-9);
        }
        // Width 4 m at both ends, 3 m in the middle (both bounds pinch in), 3.5 m between.
        assert!((l.half_width[0] - 2.0).abs() < 1e-9);
        assert!((l.half_width[10] - 1.5).abs() < 1e-9);
        assert!((l.half_width[5] - 1.75).abs() < 1e-9);
        assert!(l.centre[10][1].abs() < 1e-9);
        assert!(l.contains([10.0, 0.0]) && !l.contains([10.0, 3.0]));
        assert!((l.heading_near([10.0, 0.0])).abs() < 0.05);
        assert!((l.midpoint()[0] - 25.0).abs() < 1e-9);
    }

    #[test]
    fn speed_limits_are_inherited_along_successors() {
        let map = Map::new(&file());
        assert_eq!(map.lane(1).unwrap().speed_limit, Some(30.0));
        assert_eq!(
            map.lane(2).unwrap().speed_limit,
            Some(30.0),
            "inherited from 1"
        );
        assert_eq!(map.lane(3).unwrap().speed_limit, None);
    }

    #[test]
    fn route_changes_lane_then_follows_successors() {
        let f = file();
        let map = Map::new(&f);
        let pp = &f.planning_problems[0];
        assert_eq!(map.lanes_for(pp.initial.position, 0.0), vec![3]);
        let r = map.route(pp).unwrap();
        assert_eq!(r.lanes, vec![3, 1, 2]);
        assert_eq!(r.cost, LANE_CHANGE_COST + 50.0);
        assert_eq!(r.goal_point, [80.0, 0.0]);
        let probe = GoalProbe {
            position: [80.0, 0.0],
            orientation: 0.0,
            velocity: 1.0,
            step: 15,
        };
        assert!(map.goal_reached(pp, &probe));
        let late = GoalProbe { step: 21, ..probe };
        let c = map.goal_checks(pp, &late)[0];
        assert!(c.position && !c.time && !c.reached());
        assert!(!map.goal_reached(
            pp,
            &GoalProbe {
                velocity: 5.0,
                ..probe
            }
        ));
        assert!(!map.goal_reached(
            pp,
            &GoalProbe {
                position: [60.0, 0.0],
                ..probe
            }
        ));
    }

    #[test]
    fn route_errors() {
        let f = file();
        let map = Map::new(&f);
        let mut pp = f.planning_problems[0].clone();
        pp.initial.position = [500.0, 500.0];
        assert!(matches!(
            map.route(&pp),
            Err(RouteError::StartOffMap { .. })
        ));
        let mut pp = f.planning_problems[0].clone();
        pp.initial.position = [75.0, 0.0];
        pp.goals[0].position = Some(GoalPosition::Lanelets(vec![3]));
        let e = map.route(&pp).unwrap_err();
        assert!(matches!(e, RouteError::Unreachable { .. }), "{e}");
        assert!(
            e.to_string().contains("[2]") && e.to_string().contains("[3]"),
            "{e}"
        );
        pp.goals[0].position = Some(GoalPosition::Shapes(vec![Shape::Circle {
            radius: 1.0,
            center: [0.0, 90.0],
        }]));
        assert!(matches!(map.route(&pp), Err(RouteError::GoalOffMap { .. })));
        // A goal without a position: the road is followed to its end.
        pp.goals[0].position = None;
        let r = map.route(&pp).unwrap();
        let starts = map.lanes_for(pp.initial.position, pp.initial.orientation);
        assert_eq!(r.lanes[0], starts[0]);
        let last = map.lane(*r.lanes.last().unwrap()).unwrap();
        assert!(
            last.successors.is_empty() || r.cost >= FOLLOW_ROAD_M,
            "{r:?}"
        );
        assert_eq!(r.goal_point, *last.centre.last().unwrap());
    }
}
