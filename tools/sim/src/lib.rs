//! # vigil-sim
//!
//! The closed-loop world of vigil: seeded road networks and the 14 Val14 scenario types,
//! IDM/MOBIL traffic and crosswalk pedestrians, a rule-based expert whose drive is each
//! scenario's log, a tracker on a kinematic bicycle model, the planner interface the service
//! plugs into, nuPlan's closed-loop score, reports, plots and the training-set export.
//!
//! Data flow of `vigil sim`: [`suite`] → [`scenario::generate`] → [`log::generate`] (traffic +
//! expert) → [`world::run`] (scene → planner → tracker, agents replayed or reactive) →
//! [`metrics::evaluate`] → [`report`].

// Loops over several parallel arrays read clearer indexed.
#![allow(clippy::needless_range_loop)]

pub mod ablation;
pub mod agent;
pub mod cli;
pub mod dataset;
pub mod expert;
pub mod geom;
pub mod html;
pub mod log;
pub mod maps;
pub mod metrics;
pub mod par;
pub mod planner;
pub mod plot;
pub mod reactive;
pub mod report;
pub mod rng;
pub mod road;
pub mod scenario;
pub mod scene;
pub mod suite;
pub mod tracker;
pub mod traffic;
pub mod vigil;
pub mod world;
