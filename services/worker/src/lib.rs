//! # vigil-worker
//!
//! What every vigil worker process shares: the loop skeleton ([`Worker`], [`run`]) the encoder,
//! planner and monitor implement, a shutdown flag set by SIGINT / SIGTERM (and by the parent's
//! death), a heartbeat publisher, and the fault-command handler through which `vigil fault`
//! makes a worker delay, drop or corrupt its own outputs. The fault handler is
//! compiled in always and inert until commanded, so the binary under test is the binary that
//! ships. A worker may start as a warm standby ([`promotion`]): ready, silent, promoted by
//! the supervisor when the worker it stands in for fails.

pub mod faults;
pub mod heartbeat;
pub mod promotion;
pub mod realtime;
pub mod shutdown;
pub mod skeleton;

pub use faults::{FaultHandler, OutputFault};
pub use heartbeat::Heartbeater;
pub use shutdown::Shutdown;
pub use skeleton::{Context, Worker, WorkerError, load_model, run};
