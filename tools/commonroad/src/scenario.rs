//! A loaded scenario: the file, its map and its time-step finding, plus the task of driving one
//! of its planning problems.

use std::fmt;
use std::path::Path;

use vigil_interfaces::{DT_NS, Header};

use crate::geom::{dist, wrap};
use crate::map::{Map, Route, RouteError};
use crate::model::{CommonRoad, PlanningProblem};
use crate::timestep::{self, TimeStepCheck};
use crate::xml::{self, ReadError};

/// How close to the planning problem's initial state a recorded vehicle must be to be the
/// ego's own recording ([`Scenario::remove_ego_twin`]), metres and radians. Two real vehicles
/// are never 0.5 m apart centre to centre.
pub const EGO_TWIN_M: f64 = 0.5;
pub const EGO_TWIN_RAD: f64 = 0.5;

/// A CommonRoad file ready to replay: what the closed loop holds.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub file: CommonRoad,
    pub map: Map,
    pub time_step: TimeStepCheck,
}

impl Scenario {
    /// Reads, checks and prepares a CommonRoad 2020a document.
    pub fn parse(text: &str) -> Result<Self, ReadError> {
        Ok(Self::from_file(xml::read(text)?))
    }

    /// Reads, checks and prepares a CommonRoad 2020a file.
    pub fn load(path: &Path) -> Result<Self, ReadError> {
        Ok(Self::from_file(xml::read_file(path)?))
    }

    pub fn from_file(file: CommonRoad) -> Self {
        let map = Map::new(&file);
        let time_step = timestep::check(&file);
        Self {
            file,
            map,
            time_step,
        }
    }

    /// The file's benchmark id.
    pub fn name(&self) -> &str {
        &self.file.header.benchmark_id
    }

    /// Seconds per time step: the data's when the header is wrong (see [`crate::timestep`]).
    pub fn dt(&self) -> f64 {
        self.time_step.effective
    }

    /// Scene time of time step `step`, nanoseconds (step 0 is time 0).
    pub fn time_ns(&self, step: usize) -> i64 {
        (step as f64 * self.dt() * 1e9).round() as i64
    }

    /// The header of the scene at `step` (sequence number = step).
    pub fn header(&self, step: usize) -> Header {
        Header::new(step as u64, self.time_ns(step))
    }

    /// Time steps per vigil tick (`DT`): 1 when the file's step is 0.1 s.
    pub fn steps_per_tick(&self) -> f64 {
        DT_NS as f64 * 1e-9 / self.dt()
    }

    /// The last time step at which any obstacle is recorded.
    pub fn last_step(&self) -> u32 {
        self.file
            .dynamic_obstacles
            .iter()
            .map(|o| o.last_step())
            .max()
            .unwrap_or(0)
    }

    /// Removes the recorded vehicle that *is* the ego of `problem` and returns its id: some
    /// conversions (highD, inD and MONA ones, CommonRoad's own ZAM scenes) keep the vehicle
    /// the planning problem was cut from among the dynamic obstacles. Left in, it sits on the
    /// ego at the start: a collision at tick 0 and an SV that is the ego's own recording. It
    /// is the obstacle recorded at the initial time step within [`EGO_TWIN_M`] of the initial
    /// position and [`EGO_TWIN_RAD`] of its heading.
    pub fn remove_ego_twin(&mut self, problem: &PlanningProblem) -> Option<u32> {
        let i = &problem.initial;
        let k = self.file.dynamic_obstacles.iter().position(|o| {
            o.states.iter().any(|s| {
                s.step == i.step
                    && dist(s.position, i.position) <= EGO_TWIN_M
                    && wrap(s.orientation - i.orientation).abs() <= EGO_TWIN_RAD
            })
        })?;
        Some(self.file.dynamic_obstacles.remove(k).id)
    }

    /// The task of driving planning problem `id`, with the default ego and scene options.
    pub fn task(&self, id: u32) -> Result<Task, RouteError> {
        let problem = self
            .file
            .planning_problem(id)
            .ok_or(RouteError::UnknownProblem { problem: id })?;
        let route = self.map.route(problem)?;
        Ok(Task {
            problem: problem.clone(),
            route,
            ego: EgoShape::default(),
            opts: SceneOptions::default(),
        })
    }

    /// The task of the file's first planning problem.
    pub fn first_task(&self) -> Result<Task, RouteError> {
        let id = self
            .file
            .planning_problems
            .first()
            .map(|p| p.id)
            .ok_or(RouteError::NoPlanningProblem)?;
        self.task(id)
    }
}

impl fmt::Display for Scenario {
    /// One line of counts and the time-step finding.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let f0 = &self.file;
        write!(
            f,
            "{}: {} lanelets, {} traffic signs, {} traffic lights, {} intersections, {} static and {} dynamic obstacles, {} planning problem(s), steps 0..={}; {}",
            self.name(),
            f0.lanelets.len(),
            f0.traffic_signs.len(),
            f0.traffic_lights.len(),
            f0.intersections.len(),
            f0.static_obstacles.len(),
            f0.dynamic_obstacles.len(),
            f0.planning_problems.len(),
            self.last_step(),
            self.time_step
        )
    }
}

/// The ego's footprint. CommonRoad planning problems do not give one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EgoShape {
    pub length: f64,
    pub width: f64,
    pub wheelbase: f64,
    /// Centre to rear axle, metres (CommonRoad's `b`).
    pub rear_axle: f64,
    /// Largest steering angle, rad.
    pub max_steer: f64,
    /// Largest steering rate, rad/s.
    pub max_steer_rate: f64,
    /// `a_max · v_switch`, m²/s³: above `v_switch` the acceleration is at most this over the
    /// speed.
    pub power_limit: f64,
    /// `a_max`, m/s²: the friction circle's radius.
    pub max_accel: f64,
}

impl Default for EgoShape {
    /// CommonRoad's benchmark vehicle 2 (BMW 320i, `parameters_vehicle2` of
    /// commonroad-vehicle-models): 4.508 m × 1.610 m, wheelbase 2.578 m (a = 1.156 m,
    /// b = 1.422 m), steering ±0.910 rad at ≤ 0.4 rad/s, a_max 11.5 m/s² with v_switch 4.755 m/s.
    fn default() -> Self {
        Self {
            length: 4.508,
            width: 1.610,
            wheelbase: 2.578,
            rear_axle: 1.422,
            max_steer: 0.910,
            max_steer_rate: 0.4,
            power_limit: 11.5 * 4.755,
            max_accel: 11.5,
        }
    }
}

/// What enters a scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneOptions {
    /// Lanelets whose centre line comes this close to the ego enter, metres.
    pub lane_range: f64,
    /// Recorded vehicles this close to the ego enter (nearest first, up to `MAX_AGENTS`), metres.
    pub agent_range: f64,
    /// Static obstacles this close enter, metres.
    pub obstacle_range: f64,
    /// Speed limit of lanelets that no speed-limit sign governs, m/s (the files need not have
    /// any: the US-101 scene has none). 30 m/s is the simulator expert's fallback too.
    pub default_speed_limit: f64,
}

impl Default for SceneOptions {
    fn default() -> Self {
        Self {
            lane_range: 100.0,
            agent_range: 100.0,
            obstacle_range: 100.0,
            default_speed_limit: 30.0,
        }
    }
}

/// Driving one planning problem of a scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    pub problem: PlanningProblem,
    pub route: Route,
    pub ego: EgoShape,
    pub opts: SceneOptions,
}
