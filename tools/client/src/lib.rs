//! # vigil-client
//!
//! How a tool or a test drives a vigil stack over the wire: start `vigil run` as a child process
//! under its own prefix ([`StackProcess::builder`]), connect to its services and drive it in
//! lockstep ([`StackClient`]), and read what it did ([`RunReport`]). It uses nothing but the
//! wire contract and iceoryx2, so no tool needs the supervisor's crate.

pub mod client;
pub mod process;

use std::path::PathBuf;

pub use client::{ClientError, StackClient};
pub use process::{ConfigSource, LOCKSTEP_DEADLINES, StackBuilder, StackProcess, numbered};
pub use vigil_interfaces::report::RunReport;

/// The `vigil` executable: the current one (tools run from the CLI start stacks of themselves).
pub fn vigil_exe() -> PathBuf {
    std::env::current_exe().unwrap_or_else(|_| PathBuf::from("vigil"))
}
