//! # vigil-commonroad
//!
//! Real recorded traffic for vigil: reads CommonRoad 2020a XML scenes (lanelet maps, recorded
//! vehicles, planning problems) and turns them into vigil's wire-format `SceneInput`s, so the
//! closed loop (`vigil commonroad`, built on this crate) can drive a planning problem among
//! the recorded vehicles and measure prediction error against what they really did.
//!
//! ```no_run
//! use vigil_commonroad::{Scenario, initial_history, scene_at};
//! let scn = Scenario::load("tests/data/USA_US101-4_1_T-1.xml".as_ref())?;
//! println!("{}", scn.time_step); // header vs. data time step
//! let task = scn.first_task()?;
//! let hist = initial_history(&task.problem);
//! let step = task.problem.initial.step as usize;
//! let scene = scene_at(&scn, &task, step, &hist, 0)?; // validated
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Modules: [`xml`] reads the file into the typed [`model`]; [`timestep`] checks the header's
//! time step against the recorded motion; [`map`] builds centre lines, the lanelet graph,
//! routes and the goal test; [`scene`] builds scenes and recorded futures; [`scenario`] holds
//! them together. [`closed_loop`] drives a file's planning problem through the real stack,
//! [`eval`] measures the run (collisions, drivable area, progress, comfort, TTC, prediction
//! error), and [`cli`] is `vigil commonroad`.

#![forbid(unsafe_code)]

pub mod cli;
pub mod closed_loop;
pub mod eval;
pub mod geom;
pub mod map;
pub mod model;
pub mod scenario;
pub mod scene;
pub mod score;
pub mod solution;
pub mod suite;
pub mod timestep;
pub mod xml;

pub use map::{GoalCheck, GoalProbe, Lane, Map, Route, RouteError};
pub use model::CommonRoad;
pub use scenario::{EgoShape, Scenario, SceneOptions, Task};
pub use scene::{
    BuildError, EgoState, ObstacleState, RecordedFuture, initial_history, obstacle_states_at,
    obstacle_states_at_time, recorded_future, recorded_future_at_time, scene_at, scene_at_time,
    scene_into, scene_into_at_time,
};
pub use solution::{Solution, SolutionError, SolutionState};
pub use timestep::{Finding, TimeStepCheck};
pub use xml::{Loc, ReadError, read, read_file};
