//! `vigil commonroad FILE...`: each file's first planning problem driven closed loop through
//! the real stack ([`crate::closed_loop`]), a table of what happened, an optional JSON report,
//! and one summary line last on stdout.
//!
//! A file that cannot be run (malformed XML, no route, a stack failure) is reported with its
//! name and the reason, counted as an error, and the run goes on with the next file; the
//! command fails at the end if any file failed.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Args;
use serde::Serialize;
use vigil_client::{ConfigSource, LOCKSTEP_DEADLINES};
use vigil_experiments::stack::StackSpec;
use vigil_interfaces::config::Config;
use vigil_model::Model;

use crate::closed_loop::{self, FileReport, Options};

/// `vigil commonroad` options.
#[derive(Args, Debug, Clone)]
pub struct CommonroadArgs {
    /// CommonRoad 2020a XML files; each file's first planning problem is run.
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,
    /// Also write every measurement of every file to this JSON file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Keep the config's wall-clock deadlines. By default the lockstep run gives every stage
    /// 2 s (as `vigil sim` does), so a loaded machine cannot change the result.
    #[arg(long)]
    pub keep_deadlines: bool,
    /// Seconds between the open-loop prediction samples (minADE/minFDE), which start 2 s
    /// into the recording (once the network has a full history of every vehicle).
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    pub prediction_every: f64,
}

/// One file's outcome, as the JSON report holds it.
#[derive(Debug, Serialize)]
pub struct Outcome {
    pub file: PathBuf,
    /// Why the file could not be run; `null` when it ran.
    pub error: Option<String>,
    pub report: Option<FileReport>,
}

/// The counts of the last line.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Summary {
    /// Files given.
    pub scenes: usize,
    /// Files that could not be run.
    pub errors: usize,
    /// Files whose run had any contact of the ego with another road user.
    pub collisions: usize,
    /// Files whose run left the lanelets by more than the drivable margin.
    pub offroad: usize,
    pub goal_reached: usize,
}

impl Summary {
    pub fn of(outcomes: &[Outcome]) -> Self {
        let ok = || outcomes.iter().filter_map(|o| o.report.as_ref());
        Self {
            scenes: outcomes.len(),
            errors: outcomes.iter().filter(|o| o.error.is_some()).count(),
            collisions: ok().filter(|r| r.collision).count(),
            offroad: ok().filter(|r| r.offroad.offroad).count(),
            goal_reached: ok().filter(|r| r.goal_reached).count(),
        }
    }
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "scenes: {}  errors: {}  collisions: {}  offroad: {}  goal_reached: {}",
            self.scenes, self.errors, self.collisions, self.offroad, self.goal_reached
        )
    }
}

#[derive(Serialize)]
struct JsonReport<'a> {
    summary: Summary,
    files: &'a [Outcome],
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.filter(|x| x.is_finite())
        .map_or_else(|| "-".into(), |x| format!("{x:.digits$}"))
}

/// The table: one row per file (an error row names the file and the reason).
pub fn table(outcomes: &[Outcome]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<22} {:>5} {:>9} {:>4} {:>5} {:>8} {:>15} {:>5} {:>5} {:>5} {:>5} {:>5} {:>6} {:>6} {:>6} {:>6} {:>6} {:>5} {:>7} {:>5}",
        "scene",
        "ticks",
        "stop",
        "goal",
        "coll",
        "offroad",
        "progress/route",
        "ratio",
        "|a|",
        "jerk",
        "yaw_r",
        "comfy",
        "minTTC",
        "minADE",
        "minFDE",
        "cvADE",
        "cvFDE",
        "pairs",
        "replans",
        "fallb"
    );
    for o in outcomes {
        let Some(r) = &o.report else {
            let _ = writeln!(
                s,
                "{:<22} error: {}",
                o.file.display(),
                o.error.as_deref().unwrap_or("?")
            );
            continue;
        };
        let coll = match (r.collision, r.at_fault_collision) {
            (false, _) => "no",
            (true, true) => "FAULT",
            (true, false) => "yes",
        };
        let _ = writeln!(
            s,
            "{:<22} {:>5} {:>9} {:>4} {:>5} {:>8} {:>15} {:>5} {:>5.2} {:>5.2} {:>5.2} {:>5} {:>6} {:>6} {:>6} {:>6} {:>6} {:>5} {:>7} {:>5}",
            r.benchmark_id,
            r.ticks,
            r.stop.name(),
            if r.goal_reached { "yes" } else { "no" },
            coll,
            format!(
                "{:.2}{}",
                r.offroad.max_m,
                if r.offroad.offroad { "!" } else { "" }
            ),
            format!(
                "{:.1}/{:.1}",
                r.progress.along_route_m, r.progress.route_to_goal_m
            ),
            opt(r.progress.ratio, 2),
            r.max_abs_accel,
            r.comfort.max_abs_jerk,
            r.comfort.max_abs_yaw_rate,
            if r.comfortable { "yes" } else { "no" },
            opt(r.min_ttc_s, 1),
            opt(r.prediction.min_ade_m, 2),
            opt(r.prediction.min_fde_m, 2),
            opt(r.prediction.cv_ade_m, 2),
            opt(r.prediction.cv_fde_m, 2),
            r.prediction.pairs,
            r.stack.replans_total,
            r.stack.fallbacks
        );
    }
    s
}

/// Run `vigil commonroad`.
pub fn commonroad(cfg: &Config, src: &ConfigSource, args: &CommonroadArgs) -> Result<()> {
    if !(args.prediction_every > 0.0 && args.prediction_every.is_finite()) {
        bail!(
            "--prediction-every {}: must be a positive number of seconds",
            args.prediction_every
        );
    }
    let model = Model::load(&cfg.model.path)
        .with_context(|| format!("loading the model from {}", cfg.model.path.display()))?;
    let mut overrides = src.overrides.clone();
    if args.keep_deadlines {
        // Still lockstep, faster than real time: no clock check.
        overrides.push("scheduling.max_clock_lead_ms=0".to_string());
    } else {
        overrides.extend(LOCKSTEP_DEADLINES.iter().map(|s| s.to_string()));
    }
    let every = ((args.prediction_every / crate::eval::DT_S).round() as usize).max(1);
    let mut outcomes = Vec::with_capacity(args.files.len());
    for (i, file) in args.files.iter().enumerate() {
        let spec = StackSpec {
            exe: vigil_client::vigil_exe(),
            config: src.path.clone(),
            overrides: overrides.clone(),
            prefix: format!("{}_cr{}_{i}", cfg.ipc.prefix, std::process::id() % 100_000),
            tick_timeout: Duration::from_secs(30),
            record: None,
        };
        let opts = Options {
            prediction_every: every,
            episode: i as u32,
        };
        let result =
            closed_loop::prepare(file).and_then(|p| closed_loop::run(&p, &spec, &model, &opts));
        outcomes.push(match result {
            Ok(r) => Outcome {
                file: file.clone(),
                error: None,
                report: Some(r),
            },
            Err(e) => {
                eprintln!("vigil commonroad: error: {e}");
                Outcome {
                    file: file.clone(),
                    error: Some(e.to_string()),
                    report: None,
                }
            }
        });
    }
    let summary = Summary::of(&outcomes);
    print!("{}", table(&outcomes));
    println!("{summary}");
    if let Some(path) = &args.json {
        let json = serde_json::to_string_pretty(&JsonReport {
            summary,
            files: &outcomes,
        })?;
        std::fs::write(path, json + "\n")
            .with_context(|| format!("writing the report {}", path.display()))?;
    }
    if summary.errors > 0 {
        bail!(
            "{} of {} file(s) could not be run (see the errors above)",
            summary.errors,
            summary.scenes
        );
    }
    Ok(())
}
