//! Command-line entry points of `vigil sim` and `vigil dataset`.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use vigil_interfaces::config::Config;

/// Where a run's configuration came from, so a tool can hand the same config to child
/// processes (`vigil run` under `--planner vigil`).
#[derive(Debug, Clone)]
pub struct ConfigSource {
    pub path: PathBuf,
    pub overrides: Vec<String>,
}

/// `vigil sim` options.
#[derive(Args, Debug, Clone)]
pub struct SimArgs {
    /// Scenario suite (a file in config/suites/ by name, or a path).
    #[arg(long, default_value = "val")]
    pub suite: String,
}

/// `vigil dataset` options.
#[derive(Args, Debug, Clone)]
pub struct DatasetArgs {
    /// Split to sample from (train seeds never overlap the val suite).
    #[arg(long, default_value = "train")]
    pub split: String,
}

/// Run `vigil sim`.
pub fn sim(_cfg: &Config, _src: &ConfigSource, _args: &SimArgs) -> Result<()> {
    anyhow::bail!("`vigil sim` is not built yet (see the issue \"The closed-loop world\"); nothing was run")
}

/// Run `vigil dataset`.
pub fn dataset(_cfg: &Config, _src: &ConfigSource, _args: &DatasetArgs) -> Result<()> {
    anyhow::bail!("`vigil dataset` is not built yet (see the issue \"The closed-loop world\"); nothing was run")
}
