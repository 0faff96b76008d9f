//! # vigil-sim
//!
//! The closed-loop world of vigil: seeded road networks and the 14 Val14 scenario types,
//! IDM/MOBIL traffic and crosswalk pedestrians, a rule-based expert whose drive is each
//! scenario's log, a tracker on a kinematic bicycle model, the planner interface the service
//! plugs into, the scenes it sends, and the training-set export. Scoring is `vigil-metric`'s;
//! the experiments (the `vigil sim` command, reports, plots, ablations) are
//! `vigil-experiments`'.
//!
//! Data flow of a run: [`suite`] → [`scenario::generate`] → [`log::generate`] (traffic +
//! expert) → [`world::run`] (scene → planner → tracker, agents replayed or reactive) →
//! [`world::evaluate_run`] (`vigil_metric::evaluate`).

#![forbid(unsafe_code)]
// Loops over several parallel arrays read clearer indexed.
#![allow(clippy::needless_range_loop)]

pub use vigil_metric::{agent, geom};

pub mod dataset;
pub mod expert;
pub mod log;
pub mod maps;
pub mod par;
pub mod planner;
pub mod reactive;
pub mod recovery;
pub mod rng;
pub mod road;
pub mod scenario;
pub mod scene;
pub mod suite;
pub mod tracker;
pub mod traffic;
pub mod world;
