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
    #[arg(value_name = "FILE", required_unless_present = "suite")]
    pub files: Vec<PathBuf>,
    /// Run a shipped suite of real recorded scenes as well: `real` (every scene of
    /// `SUITE_DIR/real`, see its `manifest.tsv`) or `real-ci` (its short CI subset).
    #[arg(long, value_name = "NAME")]
    pub suite: Option<String>,
    /// Where the suites live (relative to the working directory).
    #[arg(long, value_name = "DIR", default_value = "tools/commonroad/suite")]
    pub suite_dir: PathBuf,
    /// Write each drive as a CommonRoad solution file `DIR/<benchmark id>.xml` (KS model,
    /// vehicle type 2), for the CommonRoad tools and benchmark.
    #[arg(long, value_name = "DIR")]
    pub solutions: Option<PathBuf>,
    /// Do not drive: score the solution files `DIR/<benchmark id>.xml` that planner NAME
    /// wrote for the files, with the closed loop's own measures (repeat to compare planners
    /// side by side, e.g. `--score vigil=a --score reactive=b`).
    #[arg(long, value_name = "NAME=DIR")]
    pub score: Vec<String>,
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
    /// The suite's source of the file (`-` for a file given by name).
    pub source: String,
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
            collisions: ok().filter(|r| r.judged.collision).count(),
            offroad: ok().filter(|r| r.judged.offroad.offroad).count(),
            goal_reached: ok().filter(|r| r.judged.goal_reached).count(),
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
    /// Open-loop prediction error pooled per source.
    sources: Vec<SourcePrediction>,
    files: &'a [Outcome],
}

/// Open-loop prediction error of every run from one source, pooled over their pairs.
#[derive(Debug, Clone, Serialize)]
pub struct SourcePrediction {
    pub source: String,
    pub scenes: usize,
    pub prediction: crate::eval::PredictionError,
}

/// The prediction error of the runs, pooled per source (in order of first appearance).
pub fn per_source(outcomes: &[Outcome]) -> Vec<SourcePrediction> {
    let mut out: Vec<SourcePrediction> = vec![];
    for o in outcomes {
        let Some(r) = &o.report else { continue };
        let i = match out.iter().position(|s| s.source == o.source) {
            Some(i) => i,
            None => {
                out.push(SourcePrediction {
                    source: o.source.clone(),
                    scenes: 0,
                    prediction: Default::default(),
                });
                out.len() - 1
            }
        };
        out[i].scenes += 1;
        out[i].prediction.merge(&r.prediction);
    }
    out
}

/// The per-source prediction table.
pub fn source_table(sources: &[SourcePrediction]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<14} {:>6} {:>6} {:>7} {:>7} {:>8} {:>7} {:>7} {:>9}",
        "source", "scenes", "pairs", "minADE", "cvADE", "stillADE", "minFDE", "cvFDE", "horizon_s"
    );
    for p in sources {
        let e = &p.prediction;
        let _ = writeln!(
            s,
            "{:<14} {:>6} {:>6} {:>7} {:>7} {:>8} {:>7} {:>7} {:>9}",
            p.source,
            p.scenes,
            e.pairs,
            opt(e.min_ade_m, 2),
            opt(e.cv_ade_m, 2),
            opt(e.still_ade_m, 2),
            opt(e.min_fde_m, 2),
            opt(e.cv_fde_m, 2),
            opt(e.mean_horizon_s, 1)
        );
    }
    s
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.filter(|x| x.is_finite())
        .map_or_else(|| "-".into(), |x| format!("{x:.digits$}"))
}

/// The off-road column: the largest distance outside the lanelets, `!` past the margin.
fn offroad_cell(o: &crate::eval::Offroad) -> String {
    format!("{:.2}{}", o.max_m, if o.offroad { "!" } else { "" })
}

/// The collision column: `no`, `FAULT` (the ego is to blame), `yes` (it was hit).
pub fn coll_word(collision: bool, at_fault: bool) -> &'static str {
    match (collision, at_fault) {
        (false, _) => "no",
        (true, true) => "FAULT",
        (true, false) => "yes",
    }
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
        let coll = coll_word(r.judged.collision, r.judged.at_fault_collision);
        let _ = writeln!(
            s,
            "{:<22} {:>5} {:>9} {:>4} {:>5} {:>8} {:>15} {:>5} {:>5.2} {:>5.2} {:>5.2} {:>5} {:>6} {:>6} {:>6} {:>6} {:>6} {:>5} {:>7} {:>5}",
            r.benchmark_id,
            r.ticks,
            r.stop.name(),
            if r.judged.goal_reached { "yes" } else { "no" },
            coll,
            offroad_cell(&r.judged.offroad),
            format!(
                "{:.1}/{:.1}",
                r.progress.along_route_m, r.progress.route_to_goal_m
            ),
            opt(r.progress.ratio, 2),
            r.max_abs_accel,
            r.judged.comfort.max_abs_jerk,
            r.judged.comfort.max_abs_yaw_rate,
            if r.judged.comfortable { "yes" } else { "no" },
            opt(r.judged.min_ttc_s, 1),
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
    let mut files: Vec<(String, PathBuf)> = args
        .files
        .iter()
        .map(|f| ("-".to_string(), f.clone()))
        .collect();
    if let Some(name) = &args.suite {
        let suite = crate::suite::Suite::load(&args.suite_dir, name)?;
        files.extend(suite.scenes.into_iter().map(|s| (s.source, s.path)));
    }
    if !args.score.is_empty() {
        return score(&files, &args.score);
    }
    if let Some(dir) = &args.solutions {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating the solutions directory {}", dir.display()))?;
    }
    let mut outcomes = Vec::with_capacity(files.len());
    for (i, (source, file)) in files.iter().enumerate() {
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
        let result = result.map_err(|e| anyhow::anyhow!("{e}")).and_then(|r| {
            if let Some(dir) = &args.solutions {
                write_solution(dir, &r)?;
            }
            Ok(r)
        });
        outcomes.push(match result {
            Ok(r) => Outcome {
                file: file.clone(),
                source: source.clone(),
                error: None,
                report: Some(r),
            },
            Err(e) => {
                eprintln!("vigil commonroad: error: {e:#}");
                Outcome {
                    file: file.clone(),
                    source: source.clone(),
                    error: Some(format!("{e:#}")),
                    report: None,
                }
            }
        });
    }
    let summary = Summary::of(&outcomes);
    let sources = per_source(&outcomes);
    print!("{}", table(&outcomes));
    if sources.len() > 1 || args.suite.is_some() {
        print!("{}", source_table(&sources));
    }
    println!("{summary}");
    if let Some(path) = &args.json {
        let json = serde_json::to_string_pretty(&JsonReport {
            summary,
            sources,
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

/// Writes a run's drive as `dir/<benchmark id>.xml`.
fn write_solution(dir: &std::path::Path, r: &FileReport) -> Result<()> {
    let path = dir.join(format!("{}.xml", r.benchmark_id));
    if r.time_step_check.contains("wrong") {
        tracing::warn!(
            file = %r.file.display(),
            "the header's time step is wrong: the solution's steps are the data's ({} s), which \
             the CommonRoad tools read at the header's",
            r.time_step_s
        );
    }
    std::fs::write(&path, r.solution.to_xml())
        .with_context(|| format!("writing the solution {}", path.display()))
}

/// One planner's solution of one file, scored.
#[derive(Debug, Serialize)]
pub struct ScoreOutcome {
    pub planner: String,
    pub file: PathBuf,
    pub source: String,
    pub error: Option<String>,
    pub scored: Option<crate::score::Scored>,
}

/// `--score NAME=DIR...`: every file's solution of every planner, scored, side by side.
fn score(files: &[(String, PathBuf)], planners: &[String]) -> Result<()> {
    let mut named = vec![];
    for p in planners {
        let Some((name, dir)) = p
            .split_once('=')
            .filter(|(n, d)| !n.is_empty() && !d.is_empty())
        else {
            bail!("--score {p}: expected NAME=DIR, e.g. --score reactive=out/reactive");
        };
        named.push((name.to_string(), PathBuf::from(dir)));
    }
    let mut rows: Vec<ScoreOutcome> = vec![];
    for (source, file) in files {
        let prepared = closed_loop::prepare(file);
        for (name, dir) in &named {
            let result = match &prepared {
                Err(e) => Err(anyhow::anyhow!("{e}")),
                Ok(p) => {
                    let path = dir.join(format!("{}.xml", p.scenario.name()));
                    crate::solution::Solution::read_file(&path)
                        .map_err(anyhow::Error::from)
                        .and_then(|sol| {
                            crate::score::score(p, &sol)
                                .with_context(|| format!("scoring {}", path.display()))
                        })
                        .with_context(|| format!("{name}: {}", path.display()))
                }
            };
            rows.push(ScoreOutcome {
                planner: name.clone(),
                file: file.clone(),
                source: source.clone(),
                error: result.as_ref().err().map(|e| format!("{e:#}")),
                scored: result.ok(),
            });
        }
    }
    print!("{}", score_table(&rows, &named));
    let mut errors = 0;
    for (name, _) in &named {
        let mine: Vec<&ScoreOutcome> = rows.iter().filter(|r| &r.planner == name).collect();
        let ok: Vec<&crate::score::Scored> =
            mine.iter().filter_map(|r| r.scored.as_ref()).collect();
        let n_err = mine.len() - ok.len();
        errors += n_err;
        let mut wall: Vec<f64> = ok.iter().filter_map(|s| s.computation_time_s).collect();
        wall.sort_by(f64::total_cmp);
        println!(
            "{name}: scenes: {}  errors: {}  goal_reached: {}  at_fault_collisions: {}  collisions: {}  offroad: {}  comfortable: {}  wall_s_median: {}",
            mine.len(),
            n_err,
            ok.iter().filter(|s| s.judged.goal_reached).count(),
            ok.iter().filter(|s| s.judged.at_fault_collision).count(),
            ok.iter().filter(|s| s.judged.collision).count(),
            ok.iter().filter(|s| s.judged.offroad.offroad).count(),
            ok.iter().filter(|s| s.judged.comfortable).count(),
            opt(wall.get(wall.len() / 2).copied(), 2)
        );
    }
    if errors > 0 {
        bail!("{errors} solution(s) could not be scored (see the table)");
    }
    Ok(())
}

/// One row per file: each planner's goal, collision, off-road, comfort and wall time.
fn score_table(rows: &[ScoreOutcome], planners: &[(String, PathBuf)]) -> String {
    let mut s = String::new();
    let _ = write!(s, "{:<34} {:<12}", "scene", "source");
    for (name, _) in planners {
        let _ = write!(
            s,
            " | {:<10} {:>4} {:>5} {:>7} {:>5} {:>7}",
            name, "goal", "coll", "offroad", "comfy", "wall_s"
        );
    }
    s.push('\n');
    for chunk in rows.chunks(planners.len().max(1)) {
        let name = chunk
            .iter()
            .find_map(|r| r.scored.as_ref().map(|c| c.benchmark_id.clone()))
            .unwrap_or_else(|| {
                chunk[0]
                    .file
                    .file_stem()
                    .map_or("?".into(), |f| f.to_string_lossy().into_owned())
            });
        let _ = write!(s, "{:<34} {:<12}", name, chunk[0].source);
        for r in chunk {
            match &r.scored {
                None => {
                    let _ = write!(
                        s,
                        " | {:<10} error: {}",
                        r.planner,
                        r.error.as_deref().unwrap_or("?")
                    );
                }
                Some(c) => {
                    let coll = coll_word(c.judged.collision, c.judged.at_fault_collision);
                    let _ = write!(
                        s,
                        " | {:<10} {:>4} {:>5} {:>7} {:>5} {:>7}",
                        r.planner,
                        if c.judged.goal_reached { "yes" } else { "no" },
                        coll,
                        offroad_cell(&c.judged.offroad),
                        if c.judged.comfortable { "yes" } else { "no" },
                        opt(c.computation_time_s, 2)
                    );
                }
            }
        }
        s.push('\n');
    }
    s
}
