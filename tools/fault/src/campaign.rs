//! Fault campaigns. (Built on the simulator's closed loop; see `run`.)

use anyhow::Result;
use vigil_interfaces::config::Config;

/// Run a campaign.
pub fn run(_cfg: &Config, _src: &vigil_sim::cli::ConfigSource, _args: &crate::cli::CampaignArgs) -> Result<()> {
    anyhow::bail!("`vigil fault campaign` is not built yet (see the issue \"Fault injection\"); nothing was run")
}
