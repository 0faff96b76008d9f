//! `vigil fault`: inject one fault into the running stack under the config's `ipc.prefix`
//! (or `VIGIL_IPC_PREFIX`), or run a campaign.

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use vigil_interfaces::config::Config;
use vigil_interfaces::*;

use crate::inject::{FaultType, Injector, corrupt_scene, worker};

/// `vigil fault` options.
#[derive(Args, Debug, Clone)]
pub struct FaultArgs {
    #[command(subcommand)]
    pub action: Action,
}

/// What to inject.
#[derive(Subcommand, Debug, Clone)]
pub enum Action {
    /// SIGKILL a worker (`--standby`: its warm standby instead; `--both`: the two at once).
    Kill {
        #[arg(long)]
        worker: String,
        #[arg(long, conflicts_with = "both")]
        standby: bool,
        #[arg(long)]
        both: bool,
    },
    /// SIGSTOP a worker for `--ms`, then SIGCONT.
    Stall {
        #[arg(long)]
        worker: String,
        #[arg(long, default_value_t = 1000)]
        ms: u64,
    },
    /// Delay each of a worker's outputs by `--ms` (for `--count` outputs or `--duration-ms`).
    Delay {
        #[arg(long)]
        worker: String,
        #[arg(long, default_value_t = 100)]
        ms: u32,
        #[arg(long, default_value_t = 10)]
        count: u32,
        #[arg(long, default_value_t = 0)]
        duration_ms: u32,
    },
    /// Drop a worker's next `--count` outputs.
    Drop {
        #[arg(long)]
        worker: String,
        #[arg(long, default_value_t = 5)]
        count: u32,
    },
    /// Corrupt (NaN in every word) a worker's next `--count` outputs.
    Corrupt {
        #[arg(long)]
        worker: String,
        #[arg(long, default_value_t = 5)]
        count: u32,
    },
    /// Make a worker lie in its next `--count` outputs: the encoder's last snapshot under the
    /// new sequence number, the planner's plan 3 m to the side or a speed spike, the monitor's verdict `Safe`
    /// whatever it found.
    Lie {
        #[arg(long)]
        worker: String,
        #[arg(long, default_value_t = 5)]
        count: u32,
    },
    /// Publish bad scenes into the stack's input, made from the latest scene it was sent:
    /// nan | backwards | repeat | overcap | teleport | flood.
    Scene {
        #[arg(long)]
        kind: String,
        #[arg(long, default_value_t = 1)]
        count: u32,
        /// Rate of a flood, Hz.
        #[arg(long, default_value_t = 1000)]
        hz: u32,
    },
    /// Random faults of every kind during a closed-loop run of a suite through the real stack.
    Campaign(crate::cli::CampaignArgs),
}

/// `vigil fault campaign` options.
#[derive(Args, Debug, Clone)]
pub struct CampaignArgs {
    /// Scenario suite (a file in config/suites/ by name, or a path).
    #[arg(long, default_value = "val")]
    pub suite: String,
    /// Faults to inject, spread over the suite's scenarios (at most one per slot of ~70 ticks).
    #[arg(long, default_value_t = 200)]
    pub faults: usize,
    /// Seed of the fault schedule (kinds, ticks, parameters).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Other agents react to the ego (IDM) instead of replaying their log.
    #[arg(long)]
    pub reactive: bool,
    /// Write the campaign report (every fault, per-kind table, both runs' metrics) as JSON.
    #[arg(long, alias = "report", value_name = "FILE")]
    pub json: Option<std::path::PathBuf>,
    /// Only these scenario types (comma-separated names).
    #[arg(long, value_delimiter = ',', value_name = "TYPES")]
    pub types: Vec<String>,
    /// Only the first N scenarios (after the type filter).
    #[arg(long, value_name = "N")]
    pub limit: Option<usize>,
    /// Parallel stacks (one scenario at a time each).
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// Skip the run without faults (no collision comparison).
    #[arg(long)]
    pub no_baseline: bool,
    /// Keep the stacks' logs in this directory (default: a temporary directory, removed when
    /// the campaign succeeds).
    #[arg(long, value_name = "DIR")]
    pub logs: Option<std::path::PathBuf>,
}

fn scene_kind(name: &str) -> Result<FaultType> {
    Ok(match name {
        "nan" => FaultType::SceneNan,
        "backwards" => FaultType::SceneBackwards,
        "repeat" => FaultType::SceneRepeat,
        "overcap" => FaultType::SceneOverCapacity,
        "teleport" => FaultType::SceneTeleport,
        "flood" => FaultType::SceneFlood,
        other => anyhow::bail!(
            "unknown scene fault `{other}` (nan, backwards, repeat, overcap, teleport, flood)"
        ),
    })
}

/// Run `vigil fault`.
pub fn fault(cfg: &Config, src: &vigil_client::ConfigSource, args: &FaultArgs) -> Result<()> {
    if let Action::Campaign(c) = &args.action {
        return crate::campaign::run(cfg, src, c);
    }
    let mut inj = Injector::connect(&cfg.ipc.prefix)
        .with_context(|| format!("connecting to the stack under prefix {}", cfg.ipc.prefix))?;
    match &args.action {
        Action::Kill {
            worker: w,
            standby,
            both,
        } => {
            let kind = worker(w)?;
            if *standby || *both {
                let pid = inj.kill_standby(kind)?;
                println!("killed {w}'s standby (pid {pid})");
            }
            if !*standby {
                let pid = inj.kill(kind)?;
                println!("killed {w} (pid {pid})");
            }
        }
        Action::Stall { worker: w, ms } => {
            let pid = inj.stall(worker(w)?, *ms)?;
            println!("stalled {w} (pid {pid}) for {ms} ms");
        }
        Action::Delay {
            worker: w,
            ms,
            count,
            duration_ms,
        } => {
            inj.command(worker(w)?, FaultKind::Delay, *ms, *count, *duration_ms)?;
            println!("delaying {w}'s outputs by {ms} ms");
        }
        Action::Drop { worker: w, count } => {
            inj.command(worker(w)?, FaultKind::Drop, 0, *count, 0)?;
            println!("dropping {w}'s next {count} outputs");
        }
        Action::Corrupt { worker: w, count } => {
            inj.command(worker(w)?, FaultKind::Corrupt, 0, *count, 0)?;
            println!("corrupting {w}'s next {count} outputs");
        }
        Action::Lie { worker: w, count } => {
            inj.command(worker(w)?, FaultKind::Lie, 0, *count, 0)?;
            println!("{w} lies in its next {count} outputs");
        }
        Action::Scene { kind, count, hz } => {
            let kind = scene_kind(kind)?;
            let (h, s) = inj
                .latest_scene(Duration::from_secs(2))?
                .context("no scene seen on the stack's input within 2 s: is a source running?")?;
            if kind == FaultType::SceneFlood {
                let period = Duration::from_secs_f64(1.0 / (*hz).max(1) as f64);
                let n = (*count).max(1) * 1000;
                let start = Instant::now();
                for k in 0..n {
                    let mut hh = h;
                    hh.seq += 1_000_000 + k as u64;
                    inj.publish_scene(&hh, &s)?;
                    let next = start + period * (k + 1);
                    if let Some(d) = next.checked_duration_since(Instant::now()) {
                        std::thread::sleep(d);
                    }
                }
                println!("flooded the input with {n} scenes at {hz} Hz");
            } else {
                for k in 0..*count {
                    let mut hh = h;
                    let mut ss = s.clone();
                    hh.seq += 1_000_000 + k as u64;
                    corrupt_scene(kind, &mut hh, &mut ss, h.scene_time_ns);
                    inj.publish_scene(&hh, &ss)?;
                }
                println!("published {count} {} scenes", kind.name());
            }
        }
        Action::Campaign(_) => unreachable!("handled above"),
    }
    Ok(())
}
