//! `vigil`: every process and tool of the service as a subcommand of one binary.
//!
//! The supervisor spawns the workers as `vigil encoder|planner|monitor` with the same config
//! file and overrides, so a stack is one executable and one config.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use vigil_interfaces::config::Config;

mod logging;

/// vigil — a real-time motion planning service: one network that jointly predicts the
/// surrounding vehicles and plans the ego, run as MPP planner and CMP safety monitor.
#[derive(Parser, Debug)]
#[command(name = "vigil", version, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Options shared by every subcommand that reads the configuration.
#[derive(Args, Debug, Clone)]
pub struct ConfigArgs {
    /// Configuration file (TOML).
    #[arg(long, short = 'c', value_name = "FILE", default_value = "config/default.toml", global = true)]
    pub config: PathBuf,
    /// Override a config key, e.g. `--set scheduling.mode=fixed` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE", global = true)]
    pub overrides: Vec<String>,
}

impl ConfigArgs {
    /// Where the config came from, for tools that start child stacks with the same config.
    pub fn source(&self) -> vigil_sim::cli::ConfigSource {
        vigil_sim::cli::ConfigSource { path: self.config.clone(), overrides: self.overrides.clone() }
    }

    /// Load and validate the configuration, then initialise logging from it.
    pub fn load(&self, process: &str) -> Result<Config> {
        let cfg = Config::load(&self.config, &self.overrides)
            .with_context(|| format!("loading configuration {}", self.config.display()))?;
        logging::init(&cfg.log.level, process);
        Ok(cfg)
    }
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run the service: the supervisor spawns encoder, planner and monitor and serves
    /// SceneInput → ActiveTrajectory until Ctrl-C / SIGTERM.
    Run(ConfigArgs),
    /// The encoder process: validates scenes, runs the backbone into shared memory.
    Encoder(ConfigArgs),
    /// The MPP planner process.
    Planner(ConfigArgs),
    /// The CMP safety monitor process.
    Monitor(ConfigArgs),
    /// Closed-loop simulation of a scenario suite, scored like nuPlan.
    Sim {
        #[command(flatten)]
        cfg: ConfigArgs,
        #[command(flatten)]
        args: vigil_sim::cli::SimArgs,
    },
    /// Export training samples from simulated logs as safetensors shards.
    Dataset {
        #[command(flatten)]
        cfg: ConfigArgs,
        #[command(flatten)]
        args: vigil_sim::cli::DatasetArgs,
    },
    /// Train the network (PyTorch, tools/train).
    Train(ConfigArgs),
    /// End-to-end latency benchmark of the stack on pinned cores.
    Bench(ConfigArgs),
    /// Inject faults into a running stack, or run a fault campaign.
    Fault(ConfigArgs),
    /// The paper's ablations on a suite.
    Ablation(ConfigArgs),
    /// Run CommonRoad 2020a scenes closed loop through the stack.
    Commonroad(ConfigArgs),
}

fn not_built(name: &str, issue: &str) -> Result<()> {
    anyhow::bail!("`vigil {name}` is not built yet (see the issue \"{issue}\"); nothing was run")
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match dispatch(cli.command) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("vigil: error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

fn dispatch(cmd: Command) -> Result<()> {
    match cmd {
        Command::Run(c) => {
            let _cfg = c.load("supervisor")?;
            not_built("run", "The service stack")
        }
        Command::Encoder(c) => {
            let _cfg = c.load("encoder")?;
            not_built("encoder", "The service stack")
        }
        Command::Planner(c) => {
            let _cfg = c.load("planner")?;
            not_built("planner", "The service stack")
        }
        Command::Monitor(c) => {
            let _cfg = c.load("monitor")?;
            not_built("monitor", "The service stack")
        }
        Command::Sim { cfg, args } => {
            let config = cfg.load("sim")?;
            vigil_sim::cli::sim(&config, &cfg.source(), &args)
        }
        Command::Dataset { cfg, args } => {
            let config = cfg.load("dataset")?;
            vigil_sim::cli::dataset(&config, &cfg.source(), &args)
        }
        Command::Train(c) => {
            let _cfg = c.load("train")?;
            not_built("train", "The network")
        }
        Command::Bench(c) => {
            let _cfg = c.load("bench")?;
            not_built("bench", "End-to-end latency on 2 cores")
        }
        Command::Fault(c) => {
            let _cfg = c.load("fault")?;
            not_built("fault", "Fault injection")
        }
        Command::Ablation(c) => {
            let _cfg = c.load("ablation")?;
            not_built("ablation", "Evaluation")
        }
        Command::Commonroad(c) => {
            let _cfg = c.load("commonroad")?;
            not_built("commonroad", "Evaluation")
        }
    }
}
