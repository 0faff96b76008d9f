//! # vigil-safety
//!
//! The non-neural checks of the service, shared by the planner (TTC of candidate plans), the
//! monitor (the active plan against CMP predictions, drivable area) and the supervisor (plan
//! validation before a plan reaches the vehicle): oriented-box footprints, collision and time
//! to collision along predicted motion, drivable-area distance, kinematics of trajectories.
//! Everything works on slices and fixed arrays and allocates nothing, because it runs every tick.

#![forbid(unsafe_code)]
// Loops over several parallel arrays read clearer indexed.
#![allow(clippy::needless_range_loop)]

pub mod drivable;
pub mod footprint;
pub mod kinematics;
pub mod shape;
pub mod ttc;
pub mod validate;

pub use footprint::Footprint;
