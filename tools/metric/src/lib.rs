//! # vigil-metric
//!
//! nuPlan's closed-loop score of one driven run ([`score`]), shared by the simulator
//! (`vigil sim`) and the real recorded scenes (`vigil commonroad`), and the data it scores:
//! planar geometry ([`geom`]) and per-tick states of the ego and the other road users
//! ([`agent`]). The map is behind the [`Road`] trait, so each world brings its own.

// Loops over several parallel arrays read clearer indexed.
#![allow(clippy::needless_range_loop)]
#![forbid(unsafe_code)]

pub mod agent;
pub mod geom;
pub mod score;

pub use score::*;

use geom::V2;

/// The step of a run, seconds (the wire contract's 0.1 s, exact in f64).
pub const DT: f64 = vigil_interfaces::DT_NS as f64 / 1e9;

/// The lane under a point, as the metrics need it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneAt {
    /// Signed lateral offset from the lane's centre line, m.
    pub lat: f64,
    /// Half the lane's width, m.
    pub half_width: f64,
    /// The lane's direction of travel at the point, rad.
    pub heading: f64,
    /// Speed limit, m/s (`None` where none applies, e.g. on a crosswalk).
    pub speed_limit: Option<f64>,
}

/// The map the metrics judge a run against.
pub trait Road {
    /// How far `p` lies outside the drivable area, m (0 inside).
    fn offroad_distance(&self, p: V2) -> f64;
    /// The road lane containing `p` whose direction is closest to `yaw`, if any.
    fn lane_at(&self, p: V2, yaw: f64) -> Option<LaneAt>;
}
