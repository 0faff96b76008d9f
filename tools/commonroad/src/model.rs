//! The typed model of a CommonRoad 2020a file: what [`crate::xml::read`] returns.
//!
//! It mirrors the file (ids, time steps, the file's own units: metres, radians, m/s, steps of
//! `timeStepSize`), checked for internal consistency (references resolve, bounds pair up, states
//! are ordered) but not converted to vigil's types; [`crate::map`] and [`crate::scene`] do that.

use vigil_interfaces::{AgentKind, LightState, ObstacleKind};

use crate::geom::P2;

/// A closed interval of a real quantity (`exact` values are intervals of width 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    pub start: f64,
    pub end: f64,
}

impl Interval {
    pub fn exact(v: f64) -> Self {
        Self { start: v, end: v }
    }
    pub fn mid(&self) -> f64 {
        0.5 * (self.start + self.end)
    }
    pub fn contains(&self, v: f64) -> bool {
        v >= self.start && v <= self.end
    }
    /// Whether the angle `a` lies on the arc from `start` counter-clockwise to `end`: CommonRoad
    /// orientation intervals are angles, so `[3.0, 3.3]` contains `-3.1`.
    pub fn contains_angle(&self, a: f64) -> bool {
        let tau = std::f64::consts::TAU;
        let width = self.end - self.start;
        if width >= tau {
            return true;
        }
        if width < 0.0 || !a.is_finite() {
            return false;
        }
        (a - self.start).rem_euclid(tau) <= width + 1e-12
    }
}

/// A closed interval of time steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepInterval {
    pub start: u32,
    pub end: u32,
}

impl StepInterval {
    pub fn contains(&self, step: u32) -> bool {
        step >= self.start && step <= self.end
    }
}

/// The root element's attributes and the file's scenario tags.
#[derive(Debug, Clone, PartialEq)]
pub struct FileHeader {
    pub benchmark_id: String,
    /// `commonRoadVersion`; always `"2020a"` once read.
    pub version: String,
    /// `timeStepSize` as the file states it, seconds. See [`crate::timestep`]: it can be wrong.
    pub time_step_size: f64,
    pub date: String,
    pub author: String,
    pub affiliation: String,
    pub source: String,
    /// Names of the `scenarioTags` children (`highway`, `intersection`, ...).
    pub tags: Vec<String>,
    /// `location` GPS latitude/longitude when present (informational: the scene frame is local).
    pub gps: Option<(f64, f64)>,
}

/// Lane-marking type of a bound or stop line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LineMarking {
    Dashed,
    Solid,
    SolidSolid,
    DashedDashed,
    SolidDashed,
    DashedSolid,
    Curb,
    LoweredCurb,
    BroadDashed,
    BroadSolid,
    Unknown,
    NoMarking,
}

impl LineMarking {
    /// Every value of the schema's `lineMarking` (checked against the XSD in the tests).
    pub(crate) const NAMES: &'static [(&'static str, LineMarking)] = &[
        ("dashed", LineMarking::Dashed),
        ("solid", LineMarking::Solid),
        ("solid_solid", LineMarking::SolidSolid),
        ("dashed_dashed", LineMarking::DashedDashed),
        ("solid_dashed", LineMarking::SolidDashed),
        ("dashed_solid", LineMarking::DashedSolid),
        ("curb", LineMarking::Curb),
        ("lowered_curb", LineMarking::LoweredCurb),
        ("broad_dashed", LineMarking::BroadDashed),
        ("broad_solid", LineMarking::BroadSolid),
        ("unknown", LineMarking::Unknown),
        ("no_marking", LineMarking::NoMarking),
    ];
}

/// The 2020a `laneletType` values (all of them: the schema's list).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LaneletType {
    Urban,
    Interstate,
    Country,
    Highway,
    Sidewalk,
    Crosswalk,
    BusLane,
    BicycleLane,
    ExitRamp,
    MainCarriageWay,
    AccessRamp,
    Shoulder,
    DriveWay,
    BusStop,
    Intersection,
    Border,
    Parking,
    Restricted,
    RestrictedArea,
    Unknown,
}

impl LaneletType {
    /// Every value of the schema's `laneletType` (checked against the XSD in the tests).
    pub(crate) const NAMES: &'static [(&'static str, LaneletType)] = &[
        ("urban", LaneletType::Urban),
        ("interstate", LaneletType::Interstate),
        ("country", LaneletType::Country),
        ("highway", LaneletType::Highway),
        ("sidewalk", LaneletType::Sidewalk),
        ("crosswalk", LaneletType::Crosswalk),
        ("busLane", LaneletType::BusLane),
        ("bicycleLane", LaneletType::BicycleLane),
        ("exitRamp", LaneletType::ExitRamp),
        ("mainCarriageWay", LaneletType::MainCarriageWay),
        ("accessRamp", LaneletType::AccessRamp),
        ("shoulder", LaneletType::Shoulder),
        ("driveWay", LaneletType::DriveWay),
        ("busStop", LaneletType::BusStop),
        ("intersection", LaneletType::Intersection),
        ("border", LaneletType::Border),
        ("parking", LaneletType::Parking),
        ("restricted", LaneletType::Restricted),
        ("restricted_area", LaneletType::RestrictedArea),
        ("unknown", LaneletType::Unknown),
    ];
}

/// One side of a lanelet.
#[derive(Debug, Clone, PartialEq)]
pub struct Bound {
    /// At least two points, as many as the other side's.
    pub points: Vec<P2>,
    pub marking: Option<LineMarking>,
}

/// A neighbouring lanelet and whether traffic on it runs the same way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Adjacent {
    pub id: u32,
    pub same_direction: bool,
}

/// A stop line: at `points` when given, otherwise at the lanelet's end.
#[derive(Debug, Clone, PartialEq)]
pub struct StopLine {
    pub points: Vec<P2>,
    pub marking: Option<LineMarking>,
    pub traffic_signs: Vec<u32>,
    pub traffic_light: Option<u32>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Lanelet {
    pub id: u32,
    pub left: Bound,
    pub right: Bound,
    pub predecessors: Vec<u32>,
    pub successors: Vec<u32>,
    pub adjacent_left: Option<Adjacent>,
    pub adjacent_right: Option<Adjacent>,
    pub stop_line: Option<StopLine>,
    pub types: Vec<LaneletType>,
    /// `userOneWay` / `userBidirectional` vehicle types, as written.
    pub user_one_way: Vec<String>,
    pub user_bidirectional: Vec<String>,
    pub traffic_signs: Vec<u32>,
    pub traffic_lights: Vec<u32>,
    /// The lowest speed limit among this lanelet's own traffic signs, m/s (see
    /// [`TrafficSign::speed_limit`]); `None` when it references none.
    pub speed_limit: Option<f64>,
}

/// One element of a traffic sign: a national sign id and its values.
#[derive(Debug, Clone, PartialEq)]
pub struct TrafficSignElement {
    pub sign_id: String,
    pub values: Vec<String>,
}

/// Sign ids whose first additional value is a maximum speed in m/s: the US "R2-1" and the
/// German "274" (the only speed-limit ids of the 2020a enumeration; the two shipped files use
/// only R2-1).
pub const SPEED_LIMIT_SIGNS: &[&str] = &["R2-1", "274"];

#[derive(Debug, Clone, PartialEq)]
pub struct TrafficSign {
    pub id: u32,
    pub elements: Vec<TrafficSignElement>,
    pub position: Option<P2>,
    pub is_virtual: bool,
    /// The lowest maximum speed of its speed-limit elements, m/s (CommonRoad stores SI units:
    /// the Peach file's 11.176 and 15.6464 are 25 and 35 mph).
    pub speed_limit: Option<f64>,
}

/// A traffic-light colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LightColor {
    Red,
    RedYellow,
    Green,
    Yellow,
    /// The light is dark (switched off or flashing out of service): no signal to obey.
    Inactive,
}

impl LightColor {
    /// Every value of the schema's `trafficLightColor` (checked against the XSD in the tests).
    pub(crate) const NAMES: &'static [(&'static str, LightColor)] = &[
        ("red", LightColor::Red),
        ("redYellow", LightColor::RedYellow),
        ("green", LightColor::Green),
        ("yellow", LightColor::Yellow),
        ("inactive", LightColor::Inactive),
    ];
    /// The wire state. Red-yellow still means stop, so it travels as red; a dark light is no
    /// light (the right-of-way rules apply, as at an unsignalled junction).
    pub fn to_wire(self) -> LightState {
        match self {
            LightColor::Red | LightColor::RedYellow => LightState::Red,
            LightColor::Green => LightState::Green,
            LightColor::Yellow => LightState::Yellow,
            LightColor::Inactive => LightState::None,
        }
    }
}

/// A phase of a traffic-light cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CycleElement {
    /// Time steps, ≥ 1.
    pub duration: u32,
    pub color: LightColor,
}

#[derive(Debug, Clone, PartialEq)]
pub struct TrafficLight {
    pub id: u32,
    /// Phases in order; may be empty (then the light has no state).
    pub cycle: Vec<CycleElement>,
    /// Time step at which the first phase starts.
    pub time_offset: u32,
    pub position: Option<P2>,
    pub direction: Option<String>,
    pub active: bool,
}

impl TrafficLight {
    /// The colour at time step `step`, as commonroad-io computes it: the cycle repeats and its
    /// first phase begins at `time_offset` (earlier steps wrap backwards into the cycle).
    /// `None` when the light is inactive or has no cycle.
    pub fn color_at(&self, step: i64) -> Option<LightColor> {
        if !self.active {
            return None;
        }
        let total: i64 = self.cycle.iter().map(|c| c.duration as i64).sum();
        if total <= 0 {
            return None;
        }
        let mut phase = (step - self.time_offset as i64).rem_euclid(total);
        for c in &self.cycle {
            if phase < c.duration as i64 {
                return Some(c.color);
            }
            phase -= c.duration as i64;
        }
        self.cycle.last().map(|c| c.color)
    }
}

/// An approach of an intersection: its incoming lanelets and where they lead.
#[derive(Debug, Clone, PartialEq)]
pub struct Incoming {
    pub id: u32,
    pub incoming_lanelets: Vec<u32>,
    pub successors_right: Vec<u32>,
    pub successors_straight: Vec<u32>,
    pub successors_left: Vec<u32>,
    pub is_left_of: Option<u32>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Intersection {
    pub id: u32,
    pub incomings: Vec<Incoming>,
}

impl Intersection {
    /// The lanelets inside the intersection: every incoming's right, straight and left successors.
    pub fn inner_lanelets(&self) -> impl Iterator<Item = u32> + '_ {
        self.incomings.iter().flat_map(|i| {
            i.successors_right
                .iter()
                .chain(&i.successors_straight)
                .chain(&i.successors_left)
                .copied()
        })
    }
}

/// A geometric shape. Obstacle shapes are relative to the obstacle's state (centre and
/// orientation default to 0); goal shapes are absolute.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    Rectangle {
        length: f64,
        width: f64,
        orientation: f64,
        center: P2,
    },
    Circle {
        radius: f64,
        center: P2,
    },
    Polygon {
        points: Vec<P2>,
    },
}

impl Shape {
    /// Length and width of the shape's axis-aligned footprint in its own frame (a rectangle's
    /// own size; a circle's diameter; a polygon's bounding box).
    pub fn length_width(&self) -> (f64, f64) {
        match self {
            Shape::Rectangle { length, width, .. } => (*length, *width),
            Shape::Circle { radius, .. } => (2.0 * radius, 2.0 * radius),
            Shape::Polygon { points } => {
                let (mut x0, mut x1, mut y0, mut y1) = (
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                );
                for p in points {
                    x0 = x0.min(p[0]);
                    x1 = x1.max(p[0]);
                    y0 = y0.min(p[1]);
                    y1 = y1.max(p[1]);
                }
                if points.is_empty() {
                    (0.0, 0.0)
                } else {
                    (x1 - x0, y1 - y0)
                }
            }
        }
    }
    /// The shape's centre (a polygon's vertex mean).
    pub fn center(&self) -> P2 {
        match self {
            Shape::Rectangle { center, .. } | Shape::Circle { center, .. } => *center,
            Shape::Polygon { points } => crate::geom::vertex_mean(points).unwrap_or([0.0, 0.0]),
        }
    }
    /// Whether the absolute point `p` lies inside the shape.
    pub fn contains(&self, p: P2) -> bool {
        match self {
            Shape::Rectangle {
                length,
                width,
                orientation,
                center,
            } => {
                let (s, c) = orientation.sin_cos();
                let d = crate::geom::sub(p, *center);
                let u = d[0] * c + d[1] * s;
                let v = -d[0] * s + d[1] * c;
                u.abs() <= 0.5 * length && v.abs() <= 0.5 * width
            }
            Shape::Circle { radius, center } => crate::geom::dist(p, *center) <= *radius,
            Shape::Polygon { points } => crate::geom::point_in_polygon(p, points),
        }
    }
    /// The shape as a polygon (a circle as a 24-gon), for overlap tests.
    pub fn polygon(&self) -> Vec<P2> {
        match self {
            Shape::Rectangle {
                length,
                width,
                orientation,
                center,
            } => crate::geom::box_corners(*center, *orientation, *length, *width),
            Shape::Circle { radius, center } => crate::geom::circle_polygon(*center, *radius),
            Shape::Polygon { points } => points.clone(),
        }
    }
}

/// The 2020a obstacle types (dynamic and static; the schema's lists).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObstacleType {
    Unknown,
    Car,
    Truck,
    Bus,
    Motorcycle,
    Bicycle,
    Pedestrian,
    PriorityVehicle,
    Train,
    Taxi,
    ParkedVehicle,
    ConstructionZone,
    RoadBoundary,
}

impl ObstacleType {
    pub(crate) const DYNAMIC: &'static [(&'static str, ObstacleType)] = &[
        ("unknown", ObstacleType::Unknown),
        ("car", ObstacleType::Car),
        ("truck", ObstacleType::Truck),
        ("bus", ObstacleType::Bus),
        ("motorcycle", ObstacleType::Motorcycle),
        ("bicycle", ObstacleType::Bicycle),
        ("pedestrian", ObstacleType::Pedestrian),
        ("priorityVehicle", ObstacleType::PriorityVehicle),
        ("train", ObstacleType::Train),
        ("taxi", ObstacleType::Taxi),
    ];
    pub(crate) const STATIC: &'static [(&'static str, ObstacleType)] = &[
        ("unknown", ObstacleType::Unknown),
        ("parkedVehicle", ObstacleType::ParkedVehicle),
        ("constructionZone", ObstacleType::ConstructionZone),
        ("roadBoundary", ObstacleType::RoadBoundary),
    ];
    /// vigil's kind of road user: every motor vehicle (and a train) is a vehicle.
    pub fn agent_kind(self) -> AgentKind {
        match self {
            ObstacleType::Car
            | ObstacleType::Truck
            | ObstacleType::Bus
            | ObstacleType::Motorcycle
            | ObstacleType::PriorityVehicle
            | ObstacleType::Train
            | ObstacleType::Taxi
            | ObstacleType::ParkedVehicle => AgentKind::Vehicle,
            ObstacleType::Bicycle => AgentKind::Cyclist,
            ObstacleType::Pedestrian => AgentKind::Pedestrian,
            ObstacleType::Unknown | ObstacleType::ConstructionZone | ObstacleType::RoadBoundary => {
                AgentKind::Unknown
            }
        }
    }
    /// vigil's kind of static obstacle.
    pub fn obstacle_kind(self) -> ObstacleKind {
        match self {
            ObstacleType::ParkedVehicle => ObstacleKind::Parked,
            _ => ObstacleKind::Static,
        }
    }
}

/// A recorded state of an obstacle. Interval values in the file are taken at their midpoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    pub step: u32,
    pub position: P2,
    pub orientation: f64,
    /// Speed along the orientation, m/s.
    pub velocity: Option<f64>,
    pub acceleration: Option<f64>,
    pub yaw_rate: Option<f64>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct DynamicObstacle {
    pub id: u32,
    pub kind: ObstacleType,
    /// At least one shape; the first decides the footprint.
    pub shapes: Vec<Shape>,
    /// The initial state followed by the trajectory, strictly increasing in `step`.
    pub states: Vec<State>,
}

impl DynamicObstacle {
    /// Length and width of the footprint (the first shape's).
    pub fn length_width(&self) -> (f64, f64) {
        self.shapes.first().map_or((0.0, 0.0), Shape::length_width)
    }
    pub fn first_step(&self) -> u32 {
        self.states.first().map_or(0, |s| s.step)
    }
    pub fn last_step(&self) -> u32 {
        self.states.last().map_or(0, |s| s.step)
    }
    /// The recorded state at time step `step`.
    pub fn state_at(&self, step: u32) -> Option<&State> {
        self.states
            .binary_search_by_key(&step, |s| s.step)
            .ok()
            .map(|i| &self.states[i])
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct StaticObstacle {
    pub id: u32,
    pub kind: ObstacleType,
    pub shapes: Vec<Shape>,
    pub state: State,
}

/// A planning problem's initial state (2020a `initialStateExact`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitialState {
    pub step: u32,
    pub position: P2,
    pub orientation: f64,
    pub velocity: f64,
    pub yaw_rate: f64,
    pub slip_angle: f64,
    pub acceleration: Option<f64>,
}

/// Where a goal state must be reached.
#[derive(Debug, Clone, PartialEq)]
pub enum GoalPosition {
    /// Inside any of the (absolute) shapes.
    Shapes(Vec<Shape>),
    /// On any of the lanelets.
    Lanelets(Vec<u32>),
}

/// One goal state: every given constraint must hold at once.
#[derive(Debug, Clone, PartialEq)]
pub struct GoalState {
    pub time: StepInterval,
    pub position: Option<GoalPosition>,
    pub orientation: Option<Interval>,
    pub velocity: Option<Interval>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct PlanningProblem {
    pub id: u32,
    pub initial: InitialState,
    /// At least one; reaching any of them solves the problem.
    pub goals: Vec<GoalState>,
}

/// A part of the file that was read past because this crate does not support it.
#[derive(Debug, Clone, PartialEq)]
pub struct Skipped {
    /// Element path and line, as in errors.
    pub at: crate::xml::Loc,
    pub what: String,
}

/// A whole CommonRoad file.
#[derive(Debug, Clone, PartialEq)]
pub struct CommonRoad {
    pub header: FileHeader,
    pub lanelets: Vec<Lanelet>,
    pub traffic_signs: Vec<TrafficSign>,
    pub traffic_lights: Vec<TrafficLight>,
    pub intersections: Vec<Intersection>,
    pub static_obstacles: Vec<StaticObstacle>,
    pub dynamic_obstacles: Vec<DynamicObstacle>,
    pub planning_problems: Vec<PlanningProblem>,
    /// Unsupported parts that were read past (e.g. obstacles given as occupancy sets).
    pub skipped: Vec<Skipped>,
}

impl CommonRoad {
    pub fn lanelet(&self, id: u32) -> Option<&Lanelet> {
        self.lanelets.iter().find(|l| l.id == id)
    }
    pub fn traffic_light(&self, id: u32) -> Option<&TrafficLight> {
        self.traffic_lights.iter().find(|l| l.id == id)
    }
    pub fn planning_problem(&self, id: u32) -> Option<&PlanningProblem> {
        self.planning_problems.iter().find(|p| p.id == id)
    }
    pub fn dynamic_obstacle(&self, id: u32) -> Option<&DynamicObstacle> {
        self.dynamic_obstacles.iter().find(|o| o.id == id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angle_intervals_wrap() {
        let i = Interval {
            start: 3.0,
            end: 3.3,
        };
        assert!(i.contains_angle(3.1));
        assert!(i.contains_angle(-3.1), "−3.1 is 3.18 modulo 2π");
        assert!(!i.contains_angle(0.0));
        assert!(
            Interval {
                start: -10.0,
                end: 10.0
            }
            .contains_angle(1.0)
        );
        assert!(
            !Interval {
                start: 1.0,
                end: 0.0
            }
            .contains_angle(0.5)
        );
        assert!(Interval::exact(0.5).contains_angle(0.5));
    }

    #[test]
    fn light_cycle_like_commonroad_io() {
        let l = TrafficLight {
            id: 1,
            cycle: vec![
                CycleElement {
                    duration: 400,
                    color: LightColor::Green,
                },
                CycleElement {
                    duration: 30,
                    color: LightColor::Yellow,
                },
                CycleElement {
                    duration: 570,
                    color: LightColor::Red,
                },
            ],
            time_offset: 590,
            position: None,
            direction: None,
            active: true,
        };
        assert_eq!(l.color_at(590), Some(LightColor::Green));
        assert_eq!(l.color_at(989), Some(LightColor::Green));
        assert_eq!(l.color_at(990), Some(LightColor::Yellow));
        assert_eq!(l.color_at(1020), Some(LightColor::Red));
        // Before the offset the cycle runs backwards: step 0 is phase 410 → yellow.
        assert_eq!(l.color_at(0), Some(LightColor::Yellow));
        assert_eq!(l.color_at(30), Some(LightColor::Red));
        let off = TrafficLight {
            active: false,
            ..l.clone()
        };
        assert_eq!(off.color_at(0), None);
        let empty = TrafficLight { cycle: vec![], ..l };
        assert_eq!(empty.color_at(0), None);
    }

    #[test]
    fn shapes_contain_their_centre() {
        let r = Shape::Rectangle {
            length: 4.0,
            width: 2.0,
            orientation: 0.5,
            center: [3.0, 4.0],
        };
        assert!(r.contains([3.0, 4.0]));
        assert!(!r.contains([3.0, 6.0]));
        let c = Shape::Circle {
            radius: 1.0,
            center: [0.0, 0.0],
        };
        assert!(c.contains(c.center()));
        let p = Shape::Polygon {
            points: vec![[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]],
        };
        assert!(p.contains(p.center()));
        assert_eq!(p.length_width(), (4.0, 4.0));
    }
}
