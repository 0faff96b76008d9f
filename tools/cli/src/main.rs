//! `vigil`: every process and tool of the service as a subcommand of one binary.
//!
//! The supervisor spawns the workers as `vigil encoder|planner|monitor` with the same config
//! file and overrides, so a stack is one executable and one config.

#![forbid(unsafe_code)]

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use vigil_interfaces::config::Config;

mod exit;
mod logging;
mod train;

/// vigil — a real-time motion planning service: one network that jointly predicts the
/// surrounding vehicles and plans the ego, run as MPP planner and CMP safety monitor.
#[derive(Parser, Debug)]
#[command(name = "vigil", version, propagate_version = true, after_help = exit::HELP)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Options shared by every subcommand that reads the configuration.
#[derive(Args, Debug, Clone)]
pub struct ConfigArgs {
    /// Configuration file (TOML).
    #[arg(
        long,
        short = 'c',
        value_name = "FILE",
        default_value = "config/default.toml",
        global = true
    )]
    pub config: PathBuf,
    /// Override a config key, e.g. `--set scheduling.mode=fixed` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE", global = true)]
    pub overrides: Vec<String>,
}

impl ConfigArgs {
    /// Arguments that give a child process this exact configuration: the same file, the same
    /// overrides, and the resolved IPC prefix (which may have come from the environment).
    pub fn child_args(&self, cfg: &Config) -> Vec<String> {
        let mut a = vec!["--config".to_string(), self.config.display().to_string()];
        for o in &self.overrides {
            a.push("--set".into());
            a.push(o.clone());
        }
        a.push("--set".into());
        a.push(format!("ipc.prefix={}", cfg.ipc.prefix));
        a
    }

    /// Where the config came from, for tools that start child stacks with the same config.
    pub fn source(&self) -> vigil_client::ConfigSource {
        vigil_client::ConfigSource {
            path: self.config.clone(),
            overrides: self.overrides.clone(),
        }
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
    Run {
        #[command(flatten)]
        cfg: ConfigArgs,
        /// Write the run report (replans by reason, fallbacks, deadline misses, restarts,
        /// plan discontinuities) as JSON to FILE on shutdown.
        #[arg(long, value_name = "FILE")]
        report: Option<PathBuf>,
        /// Real-time placement (`--set realtime.enabled=true`): the planner on a core of its
        /// own, the encoder, monitor and supervisor on the first; SCHED_FIFO at
        /// `realtime.priority` where permitted.
        #[arg(long)]
        rt: bool,
        /// Record every message of the run to this MCAP file (`vigil record` as a child
        /// process, started before the stack so that the first tick is in it; its failure
        /// costs the recording, never the drive).
        #[arg(long, value_name = "FILE")]
        record: Option<PathBuf>,
        /// Serve a live view of the run (the recording's Foxglove channels) over the Foxglove
        /// WebSocket protocol on this port of localhost; open it in Foxglove with "Open
        /// connection" → `ws://localhost:PORT`.
        #[arg(long, value_name = "PORT")]
        foxglove: Option<u16>,
    },
    /// Record a running stack (its `ipc.prefix`) to an MCAP file until Ctrl-C: raw samples for
    /// `vigil replay`, Foxglove schemas for viewing.
    Record {
        #[command(flatten)]
        cfg: ConfigArgs,
        #[command(flatten)]
        args: vigil_record::cli::RecordArgs,
    },
    /// Feed a recording's scenes to a fresh stack in lockstep and compare every output with the
    /// recording (exit 7 when they differ).
    Replay {
        #[command(flatten)]
        cfg: ConfigArgs,
        #[command(flatten)]
        args: vigil_record::cli::ReplayArgs,
    },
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
        args: vigil_experiments::cli::SimArgs,
    },
    /// Export training samples from simulated logs as safetensors shards.
    Dataset {
        #[command(flatten)]
        cfg: ConfigArgs,
        #[command(flatten)]
        args: vigil_experiments::cli::DatasetArgs,
    },
    /// Train the network: runs tools/train/reproduce.sh (dataset export, PyTorch training,
    /// export to config/model, parity fixtures, evaluation). Needs a Python with the packages
    /// of tools/train/requirements.txt.
    Train {
        #[command(flatten)]
        cfg: ConfigArgs,
        #[command(flatten)]
        args: train::TrainArgs,
    },
    /// End-to-end latency benchmark of the stack on pinned cores.
    Bench {
        #[command(flatten)]
        cfg: ConfigArgs,
        #[command(flatten)]
        args: vigil_bench::cli::BenchArgs,
    },
    /// Inject faults into a running stack, or run a fault campaign.
    Fault {
        #[command(flatten)]
        cfg: ConfigArgs,
        #[command(flatten)]
        args: vigil_fault::cli::FaultArgs,
    },
    /// The paper's ablations on a suite, through the real stack (Markdown tables and a plot).
    Ablation {
        #[command(flatten)]
        cfg: ConfigArgs,
        #[command(flatten)]
        args: vigil_experiments::ablation::AblationArgs,
    },
    /// Run CommonRoad 2020a scenes closed loop through the stack.
    Commonroad {
        #[command(flatten)]
        cfg: ConfigArgs,
        #[command(flatten)]
        args: vigil_commonroad::cli::CommonroadArgs,
    },
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match dispatch(cli.command) {
        Ok(code) => std::process::ExitCode::from(code),
        Err(e) => exit::report(&e),
    }
}

/// Run a command; `Ok` carries the exit code of a command that ran to its end.
fn dispatch(cmd: Command) -> Result<u8> {
    match cmd {
        Command::Run {
            mut cfg,
            report,
            rt,
            record,
            foxglove,
        } => {
            if rt {
                cfg.overrides.push("realtime.enabled=true".into());
            }
            let config = cfg.load("supervisor")?;
            let shutdown = vigil_worker::Shutdown::install();
            let exe = std::env::current_exe().context("locating the vigil executable")?;
            // A recording that cannot start is reported, and the stack runs without it: the
            // drive never depends on the black box.
            let recorder = (record.is_some() || foxglove.is_some())
                .then(|| {
                    vigil_record::child::RecorderChild::start(
                        &exe,
                        &cfg.child_args(&config),
                        record.as_deref(),
                        foxglove,
                    )
                    .inspect_err(|e| tracing::error!("running without a recording: {e:#}"))
                    .ok()
                })
                .flatten();
            let spawn = vigil_supervisor::run::SpawnConfig {
                exe,
                args: cfg.child_args(&config),
            };
            let r = vigil_supervisor::run::run(&config, &spawn, shutdown);
            if let Some(rec) = recorder {
                rec.stop();
            }
            let r = r.context("running the supervisor")?;
            tracing::info!("{}", r.summary());
            if let Some(path) = report {
                std::fs::write(&path, serde_json::to_string_pretty(&r)?)
                    .with_context(|| format!("writing the report {}", path.display()))?;
            }
            if r.workers_given_up.is_empty() {
                Ok(exit::OK)
            } else {
                tracing::error!(given_up = ?r.workers_given_up, "stopped with workers given up");
                Ok(exit::WORKER_GIVEN_UP)
            }
        }
        Command::Encoder(c) => {
            let config = c.load("encoder")?;
            vigil_worker::shutdown::die_with_parent();
            vigil_encoder::run(&config, &vigil_worker::Shutdown::install()).context("encoder")?;
            Ok(exit::OK)
        }
        Command::Planner(c) => {
            let config = c.load("planner")?;
            vigil_worker::shutdown::die_with_parent();
            vigil_planner::run(&config, &vigil_worker::Shutdown::install()).context("planner")?;
            Ok(exit::OK)
        }
        Command::Monitor(c) => {
            let config = c.load("monitor")?;
            vigil_worker::shutdown::die_with_parent();
            vigil_monitor::run(&config, &vigil_worker::Shutdown::install()).context("monitor")?;
            Ok(exit::OK)
        }
        Command::Sim { cfg, args } => {
            let config = cfg.load("sim")?;
            vigil_experiments::cli::sim(&config, &cfg.source(), &args)?;
            Ok(exit::OK)
        }
        Command::Dataset { cfg, args } => {
            let config = cfg.load("dataset")?;
            vigil_experiments::cli::dataset(&config, &cfg.source(), &args)?;
            Ok(exit::OK)
        }
        Command::Train { cfg, args } => {
            let _config = cfg.load("train")?;
            train::train(&cfg.config, &args)
        }
        Command::Bench { cfg, args } => {
            let config = cfg.load("bench")?;
            vigil_bench::cli::bench(&config, &cfg.config, &cfg.overrides, &args)?;
            Ok(exit::OK)
        }
        Command::Fault { cfg, args } => {
            if !cfg!(feature = "fault-injection") {
                anyhow::bail!(
                    "this vigil was built without the fault-injection feature (the vehicle build): \
                     its workers obey no fault command; build with default features to inject faults"
                );
            }
            let config = cfg.load("fault")?;
            vigil_fault::cli::fault(&config, &cfg.source(), &args)?;
            Ok(exit::OK)
        }
        Command::Ablation { cfg, args } => {
            let config = cfg.load("ablation")?;
            vigil_experiments::ablation::ablation(&config, &cfg.source(), &args)?;
            Ok(exit::OK)
        }
        Command::Record { cfg, args } => {
            let config = cfg.load("recorder")?;
            // Under `vigil run --record` the recorder outlives nothing: SIGTERM on the parent's
            // death, and the file is finished cleanly.
            vigil_worker::shutdown::die_with_parent();
            vigil_record::cli::record(&config, &args, &vigil_worker::Shutdown::install())?;
            Ok(exit::OK)
        }
        Command::Replay { cfg, args } => {
            let config = cfg.load("replay")?;
            let o = vigil_record::cli::replay(&cfg.source(), &config, &args)?;
            let counts: Vec<String> = o.compared.iter().map(|(k, v)| format!("{v} {k}")).collect();
            match &o.first_difference {
                None => {
                    println!(
                        "identical: {} scenes replayed; compared {}",
                        o.scenes,
                        counts.join(", ")
                    );
                    Ok(exit::OK)
                }
                Some(d) => {
                    println!("differs: {d}");
                    println!(
                        "({} scenes replayed; compared {})",
                        o.scenes,
                        counts.join(", ")
                    );
                    Ok(exit::DIFFERS)
                }
            }
        }
        Command::Commonroad { cfg, args } => {
            let config = cfg.load("commonroad")?;
            vigil_commonroad::cli::commonroad(&config, &cfg.source(), &args)?;
            Ok(exit::OK)
        }
    }
}
