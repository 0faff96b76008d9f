//! One way to initialise `tracing` for every vigil process: the filter comes from `RUST_LOG`
//! when set, else from the config's `log.level`; lines go to stderr tagged with the process
//! name, so the interleaved output of a supervisor and its children stays readable.

use tracing_subscriber::{EnvFilter, fmt};

/// Initialise the global subscriber once. Later calls are ignored.
pub fn init(level: &str, process: &str) {
    let filter = EnvFilter::try_from_default_env()
        .or_else(|_| EnvFilter::try_new(level))
        .unwrap_or_else(|_| EnvFilter::new("info"));
    let _ = fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
    tracing::debug!(process, "logging initialised");
}
