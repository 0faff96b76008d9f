//! # vigil-supervisor
//!
//! The process that owns a stack: it creates every iceoryx2 service, spawns the encoder,
//! planner and monitor, runs the paper's adaptive scheduler (`T_plan = n·T_safe`, replan when
//! the cycle ends or the monitor sees danger), enforces deadlines, validates and stitches plans,
//! falls back to a minimal-risk manoeuvre when no valid, safe plan is available, watches and
//! restarts its workers, and publishes the `ActiveTrajectory` the vehicle tracks, every tick.
//!
//! The decision logic ([`scheduler`], [`stitch`], [`fallback`]) is pure and unit-tested without
//! processes; [`run`] is the IPC shell around it, [`children`] the process management.

pub mod children;
pub mod cpu;

pub mod fallback;
pub mod lost;
pub mod notify;
pub mod precheck;
pub mod run;
pub mod scheduler;
pub mod sigchld;
pub mod stitch;
