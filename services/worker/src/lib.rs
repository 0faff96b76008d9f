//! # vigil-worker
//!
//! The run-loop pieces every vigil process shares: a shutdown flag set by SIGINT / SIGTERM (and
//! by the parent's death), a heartbeat publisher, and the fault-command handler through which
//! `vigil fault` makes a worker delay, drop or corrupt its own outputs. The fault handler is
//! compiled in always and inert until commanded, so the binary under test is the binary that
//! ships.

pub mod faults;
pub mod heartbeat;
pub mod shutdown;

pub use faults::{FaultHandler, OutputFault};
pub use heartbeat::Heartbeater;
pub use shutdown::Shutdown;
