//! The exit codes of every `vigil` command, documented in `vigil --help` and the README.
//!
//! Distinct from clap's usage status 2 so that a service manager or a test can tell a bad
//! configuration from a missing model from a broken IPC setup without reading the log.

use std::process::ExitCode;

use vigil_interfaces::config::ConfigError;
use vigil_interfaces::ipc::IpcError;
use vigil_model::LoadError;
use vigil_worker::WorkerError;

/// Success.
pub const OK: u8 = 0;
/// Any failure not listed below (I/O, a tool's own check failing, a child that crashed).
pub const FAILURE: u8 = 1;
/// The command line is wrong (clap's own status; listed so the codes stay distinct).
#[allow(dead_code)]
pub const USAGE: u8 = 2;
/// The configuration file is missing or unreadable, or a key or value is wrong.
pub const CONFIG: u8 = 3;
/// Inter-process communication failed (iceoryx2 services, shared memory, the prefix).
pub const IPC: u8 = 4;
/// The model (`model.path`) is missing or its weights or `model.json` are wrong.
pub const MODEL: u8 = 5;
/// `vigil run` stopped after giving up a worker that kept failing (it published minimal-risk
/// stops from then on).
pub const WORKER_GIVEN_UP: u8 = 6;
/// `vigil replay`: the replayed stack's outputs differ from the recording (the first difference
/// is printed).
pub const DIFFERS: u8 = 7;

/// The text of `vigil --help`'s exit-code section.
pub const HELP: &str = "Exit codes: 0 success, 1 other failure, 2 usage, 3 configuration, 4 IPC, \
                        5 model, 6 a worker was given up (vigil run), 7 the replay differs \
                        from the recording (vigil replay).";

/// The exit code of an error: the first cause in its chain that has one.
pub fn code_of(e: &anyhow::Error) -> u8 {
    for cause in e.chain() {
        if cause.is::<ConfigError>() {
            return CONFIG;
        }
        if cause.is::<IpcError>() {
            return IPC;
        }
        if cause.is::<LoadError>() {
            return MODEL;
        }
        if let Some(w) = cause.downcast_ref::<WorkerError>() {
            return match w {
                WorkerError::Ipc(_) => IPC,
                WorkerError::Model { .. } => MODEL,
                WorkerError::Realtime(_) | WorkerError::Promotion(_) => FAILURE,
            };
        }
        if let Some(s) = cause.downcast_ref::<vigil_supervisor::run::SupervisorError>() {
            return match s {
                vigil_supervisor::run::SupervisorError::Ipc(_)
                | vigil_supervisor::run::SupervisorError::PrefixInUse { .. } => IPC,
                vigil_supervisor::run::SupervisorError::Spawn { .. }
                | vigil_supervisor::run::SupervisorError::Realtime(_)
                | vigil_supervisor::run::SupervisorError::Signal(_) => FAILURE,
            };
        }
    }
    FAILURE
}

/// Print the error and turn it into the process's exit code.
pub fn report(e: &anyhow::Error) -> ExitCode {
    eprintln!("vigil: error: {}", message(e));
    ExitCode::from(code_of(e))
}

/// The error and its causes, each said once: the libraries' errors name their source in
/// their own message as well as exposing it, and `{:#}` would print it again after them.
pub fn message(e: &anyhow::Error) -> String {
    let mut msg = String::new();
    for cause in e.chain() {
        let t = cause.to_string();
        if !msg.contains(&t) {
            if !msg.is_empty() {
                msg.push_str(": ");
            }
            msg.push_str(&t);
        }
    }
    msg
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn causes_are_said_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let e = anyhow::Error::new(vigil_model::LoadError::Io {
            path: "/m/model.json".into(),
            source: io,
        })
        .context("loading the model");
        assert_eq!(
            message(&e),
            "loading the model: /m/model.json: no such file"
        );
    }
}
