//! # vigil-fault
//!
//! Make failure easy to cause: `vigil fault` acts on a running stack found by its IPC prefix.
//! Process faults (`kill`, `stall`) use real signals on the worker's PID (learnt from its
//! heartbeats); output faults (`delay`, `drop`, `corrupt`) are `FaultCommand`s the workers obey
//! on their own outputs; input faults publish bad scenes into the stack's input. The
//! [`safety`] module judges every published trajectory: the one number that must stay 0.

pub mod campaign;
pub mod cli;
pub mod inject;
pub mod safety;
pub mod schedule;
pub mod stack;
pub mod stats;
