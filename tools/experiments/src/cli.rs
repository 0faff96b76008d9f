//! Command-line entry points of `vigil sim` and `vigil dataset`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
pub use vigil_client::{ConfigSource, LOCKSTEP_DEADLINES};
use vigil_interfaces::config::Config;
use vigil_sim::planner::{self, Planner};
use vigil_sim::scenario::ScenarioType;
use vigil_sim::suite::Suite;
use vigil_sim::world::{AgentMode, RunOptions};

use crate::report::{Report, ScenarioReport};

/// `vigil sim` options.
#[derive(Args, Debug, Clone)]
pub struct SimArgs {
    /// Scenario suite (a file in config/suites/ by name, or a path).
    #[arg(long, default_value = "val")]
    pub suite: String,
    /// Planner driving the ego: vigil (the real service stack over iceoryx2, in lockstep) |
    /// log | expert | cv.
    #[arg(long, default_value = "vigil")]
    pub planner: String,
    /// Under `--planner vigil`: keep the config's wall-clock deadlines. By default a lockstep
    /// run gives every stage 2 s, so a loaded machine cannot change the result (latency is
    /// what `vigil bench` measures).
    #[arg(long)]
    pub keep_deadlines: bool,
    /// Other agents follow their logged path with IDM reacting to the ego (R) instead of
    /// replaying their log (NR).
    #[arg(long)]
    pub reactive: bool,
    /// Write every per-scenario metric to this JSON file.
    #[arg(long, value_name = "FILE")]
    pub report: Option<PathBuf>,
    /// Draw each scenario top-down into this directory (PNG).
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
    /// Only these scenario types (comma-separated names).
    #[arg(long, value_delimiter = ',', value_name = "TYPES")]
    pub types: Vec<String>,
    /// Only the first N scenarios (after the type filter).
    #[arg(long, value_name = "N")]
    pub limit: Option<usize>,
    /// Parallel jobs (with `--planner vigil`: one stack per job); default: the number of cores.
    #[arg(long, default_value_t = default_jobs())]
    pub jobs: usize,
    /// Show the stacks' own log (per-plan warnings, debug level) instead of only counting what
    /// they did in the summary.
    #[arg(long, short = 'v')]
    pub verbose: bool,
    /// Write an HTML report (summary tables, per-scenario frame strips with the plan, the
    /// monitor's predictions and the replan events) into DIR/index.html.
    #[arg(long, value_name = "DIR")]
    pub html: Option<PathBuf>,
    /// Check every scene with the wire contract's validation.
    #[arg(long)]
    pub validate: bool,
    /// Under `--planner vigil`: record each stack's run to an MCAP file (`vigil run --record`);
    /// job 0 writes FILE, job j writes FILE with `.j` before its extension. `vigil replay`
    /// feeds it back.
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
}

/// `vigil dataset` options.
#[derive(Args, Debug, Clone)]
pub struct DatasetArgs {
    /// Split to sample from (train seeds never overlap the val suite).
    #[arg(long, default_value = "train")]
    pub split: String,
    /// Suite to take the scenarios from (default: the one named like the split).
    #[arg(long)]
    pub suite: Option<String>,
    /// Scenarios to simulate (round-robin over the suite's types).
    #[arg(long, default_value_t = 100)]
    pub scenarios: usize,
    /// Stop after this many samples.
    #[arg(long)]
    pub samples: Option<usize>,
    /// Output directory of the shards.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Ticks between windows of one log.
    #[arg(long, default_value_t = 10)]
    pub stride: usize,
    /// Samples per shard.
    #[arg(long, default_value_t = 1000)]
    pub shard_size: usize,
    /// Worker threads (with `--dagger`: one stack per job); default: the number of cores.
    #[arg(long, default_value_t = default_jobs())]
    pub jobs: usize,
    /// Perturbed copies per window: the ego pushed off the expert's path for 2 s (lateral drift
    /// up to 1.8 m, speed error), labelled by the expert's recovery with the traffic reacting.
    #[arg(long, default_value_t = 0)]
    pub perturb: usize,
    /// One round of DAgger: drive each scenario closed loop with the service stack (the
    /// config's model), and label the states it visited with the expert's drive from there.
    #[arg(long)]
    pub dagger: bool,
    /// Leave out the windows of the expert's own log (e.g. a DAgger-only export).
    #[arg(long)]
    pub no_expert: bool,
    /// Featurisation rules of the samples (`v1`: what the shipped v1 checkpoint was trained
    /// on; `v2`: the ego's neighbours by closest approach and the route, a 5 m route of at
    /// most 32 points); a model trained on the set must carry the same `features` in its
    /// model.json.
    #[arg(long, default_value = "v2")]
    pub features: vigil_model::features::Rules,
}

/// The number of cores this process may run on (1 when unknown).
pub fn default_jobs() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// The log level of the stacks a lockstep run starts: quiet unless asked (everything they would
/// warn about per tick is counted in their run reports and printed in the summary).
pub fn stack_log_level(verbose: bool) -> &'static str {
    if verbose {
        "log.level=debug"
    } else {
        "log.level=error"
    }
}

pub(crate) fn progress(n: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(n);
    pb.set_style(
        ProgressStyle::with_template(&format!(
            "{{spinner}} {what} [{{bar:40}}] {{pos}}/{{len}} {{elapsed_precise}} eta {{eta}} {{msg}}"
        ))
        .unwrap()
        .progress_chars("=> "),
    );
    pb
}

/// Which planner a run uses, and how to make one per job.
#[derive(Debug, Clone)]
pub enum PlannerChoice {
    /// An in-process baseline by name (`log`, `expert`, `cv`).
    InProcess(String),
    /// The real stack; job `j` runs its own stack under `prefix` + `j`.
    Vigil(crate::stack::StackSpec),
}

impl PlannerChoice {
    /// The planner called `name`; `vigil` starts stacks from `src` with `overrides` added.
    pub fn from_name(
        name: &str,
        src: &ConfigSource,
        cfg: &Config,
        overrides: &[String],
    ) -> Result<Self> {
        if name == "vigil" {
            let mut o = src.overrides.clone();
            o.extend(overrides.iter().cloned());
            return Ok(PlannerChoice::Vigil(crate::stack::StackSpec {
                exe: vigil_client::vigil_exe(),
                config: src.path.clone(),
                overrides: o,
                prefix: format!("{}_sim{}", cfg.ipc.prefix, std::process::id() % 100_000),
                tick_timeout: std::time::Duration::from_secs(30),
                record: None,
            }));
        }
        planner::by_name(name).map_err(|e| anyhow::anyhow!("--planner: {e} (or vigil)"))?;
        Ok(PlannerChoice::InProcess(name.to_string()))
    }

    /// The name in reports.
    pub fn name(&self) -> &str {
        match self {
            PlannerChoice::InProcess(n) => n,
            PlannerChoice::Vigil(_) => "vigil",
        }
    }

    /// A planner for job `job`.
    pub fn make(&self, job: usize) -> Result<Box<dyn Planner>> {
        match self {
            PlannerChoice::InProcess(n) => Ok(planner::by_name(n)?),
            PlannerChoice::Vigil(spec) => {
                let mut spec = spec.clone();
                spec.prefix = format!("{}_{job}", spec.prefix);
                if job > 0 {
                    spec.record = spec.record.map(|f| vigil_client::numbered(&f, job));
                }
                Ok(Box::new(crate::stack::VigilPlanner::start(&spec)?))
            }
        }
    }
}

/// Run a suite with `choice` and return the report and the planners' counters.
/// (Also the library entry point of tests and of the other tools: ablation, fault campaign.)
#[allow(clippy::too_many_arguments)]
pub fn run_suite(
    suite: &Suite,
    selected: &[usize],
    choice: &PlannerChoice,
    mode: AgentMode,
    jobs: usize,
    validate: bool,
    plots: Option<&Path>,
    pb: Option<&ProgressBar>,
) -> Result<(Report, Vec<(String, u64)>)> {
    run_suite_html(
        suite, selected, choice, mode, jobs, validate, plots, None, pb,
    )
}

/// [`run_suite`], also drawing the HTML report's frames into `html` (see [`crate::html`]).
#[allow(clippy::too_many_arguments)]
pub fn run_suite_html(
    suite: &Suite,
    selected: &[usize],
    choice: &PlannerChoice,
    mode: AgentMode,
    jobs: usize,
    validate: bool,
    plots: Option<&Path>,
    html: Option<&Path>,
    pb: Option<&ProgressBar>,
) -> Result<(Report, Vec<(String, u64)>)> {
    if let Some(dir) = plots {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating the plot directory {}", dir.display()))?;
    }
    let job = std::sync::atomic::AtomicUsize::new(0);
    let (results, counters) = vigil_sim::par::map_fold(
        selected.len(),
        jobs,
        || {
            choice
                .make(job.fetch_add(1, std::sync::atomic::Ordering::Relaxed))
                .map_err(|e| format!("{e:#}"))
        },
        |p: &mut std::result::Result<Box<dyn Planner>, String>, k| -> Result<ScenarioReport> {
            let p = p
                .as_mut()
                .map_err(|e| anyhow::anyhow!("starting the planner: {e}"))?;
            let idx = selected[k];
            guarded(&suite.entries[idx], || {
                run_one(suite, idx, p, mode, validate, plots, html, pb)
            })
        },
        |p| p.map(|p| p.counters()).unwrap_or_default(),
    );
    let mut reports = Vec::with_capacity(results.len());
    for r in results {
        reports.push(r?);
    }
    let mut sum: Vec<(String, u64)> = vec![];
    for c in counters.into_iter().flatten() {
        match sum.iter_mut().find(|x| x.0 == c.0) {
            Some(x) => x.1 += c.1,
            None => sum.push(c),
        }
    }
    Ok((
        Report::new(&suite.name, choice.name(), mode.tag(), reports),
        sum,
    ))
}

/// Run `f`, turning a panic into an error that names the scenario (a bug in one scenario must
/// not take a whole suite or export down without saying which).
fn guarded<R>(e: &vigil_sim::suite::Entry, f: impl FnOnce() -> Result<R>) -> Result<R> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(p) => {
            let msg = p
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_default();
            bail!(
                "scenario {} #{} (seed {}): the simulator panicked: {msg}",
                e.kind.name(),
                e.index,
                e.seed
            )
        }
    }
}

/// Frames every 3 s and the event ticks of one run, for the HTML report in `dir`.
fn html_frames(
    dir: &Path,
    idx: usize,
    scn: &vigil_sim::scenario::Scenario,
    rec: &vigil_sim::world::RunRecord,
) -> Result<crate::html::Timeline> {
    use vigil_interfaces::events;
    let frames_dir = dir.join("frames");
    std::fs::create_dir_all(&frames_dir)
        .with_context(|| format!("creating {}", frames_dir.display()))?;
    let mut tl = crate::html::Timeline {
        ticks: rec.events.len(),
        ..Default::default()
    };
    for (k, &e) in rec.events.iter().enumerate() {
        if e & events::REPLANNED != 0 {
            tl.replans.push(k);
        }
        if e & events::FALLBACK != 0 {
            tl.fallbacks.push(k);
        }
        if e & events::DANGER != 0 {
            tl.dangers.push(k);
        }
    }
    let last = rec.events.len().saturating_sub(1) / 10 * 10;
    let mut ticks: Vec<usize> = (0..=last).step_by(30).collect();
    if ticks.last() != Some(&last) {
        ticks.push(last);
    }
    for t in ticks {
        let name = format!("frames/{idx:04}_{t:03}.png");
        crate::plot::draw_frame(&dir.join(&name), scn, rec, t, 260)?;
        let candidates = rec
            .candidates
            .iter()
            .find(|c| c.0 == t)
            .map_or(vec![], |c| c.1.clone());
        tl.frames.push(crate::html::Frame {
            tick: t,
            file: name,
            candidates,
        });
    }
    Ok(tl)
}

#[allow(clippy::too_many_arguments)]
fn run_one(
    suite: &Suite,
    idx: usize,
    p: &mut Box<dyn Planner>,
    mode: AgentMode,
    validate: bool,
    plots: Option<&Path>,
    html: Option<&Path>,
    pb: Option<&ProgressBar>,
) -> Result<ScenarioReport> {
    let scn = suite.scenario(idx)?;
    let log = vigil_sim::log::generate(&scn);
    let mut seq = (idx * suite.ticks) as u64;
    let rec = vigil_sim::world::run(
        &scn,
        &log,
        p.as_mut(),
        RunOptions { mode, validate },
        &mut seq,
    )?;
    let m = vigil_sim::world::evaluate_run(&scn, &log, &rec);
    if let Some(dir) = plots {
        let file = dir.join(format!(
            "{:04}_{}_{:03}.png",
            idx,
            scn.kind.name(),
            suite.entries[idx].index
        ));
        if let Err(e) = crate::plot::draw(&file, &scn, &log, &rec, &m) {
            tracing::warn!("{e}");
        }
    }
    let timeline = match html {
        Some(dir) => Some(html_frames(dir, idx, &scn, &rec)?),
        None => None,
    };
    if let Some(pb) = pb {
        pb.inc(1);
    }
    tracing::debug!(scenario = %scn.name, score = m.score, "scenario done");
    Ok(ScenarioReport {
        name: scn.name.clone(),
        scenario_type: scn.kind,
        seed: scn.seed,
        index: scn.index,
        metrics: m,
        monitor_ade_m: rec.prediction_error().map(|e| e.0),
        monitor_fde_m: rec.prediction_error().and_then(|e| e.1),
        timeline,
    })
}

/// Run `vigil sim`.
pub fn sim(cfg: &Config, src: &ConfigSource, args: &SimArgs) -> Result<()> {
    let suite = Suite::load(&args.suite, &src.suites_dir())?;
    let selected = suite.select(&args.types, args.limit)?;
    let mut lockstep: Vec<String> = if args.keep_deadlines {
        // Still lockstep, faster than real time: no clock check, and the simulator decides
        // when the next scene comes.
        vec![
            "scheduling.max_clock_lead_ms=0".to_string(),
            "deadline.source_silence_ms=0".to_string(),
        ]
    } else {
        LOCKSTEP_DEADLINES.iter().map(|s| s.to_string()).collect()
    };
    lockstep.push(stack_log_level(args.verbose).to_string());
    let mut choice = PlannerChoice::from_name(&args.planner, src, cfg, &lockstep)?;
    if let Some(file) = &args.record {
        match &mut choice {
            PlannerChoice::Vigil(spec) => spec.record = Some(file.clone()),
            PlannerChoice::InProcess(_) => bail!("--record records the stack: use --planner vigil"),
        }
    }
    if args.jobs == 0 {
        bail!("--jobs 0: need at least one worker");
    }
    let mode = if args.reactive {
        AgentMode::Reactive
    } else {
        AgentMode::NonReactive
    };
    let pb = progress(selected.len() as u64, "scenarios");
    let t0 = Instant::now();
    let (report, counters) = run_suite_html(
        &suite,
        &selected,
        &choice,
        mode,
        args.jobs,
        args.validate,
        args.plots.as_deref(),
        args.html.as_deref(),
        Some(&pb),
    )?;
    if let Some(dir) = &args.html {
        let timelines: Vec<_> = report
            .scenarios
            .iter()
            .map(|s| s.timeline.clone().unwrap_or_default())
            .collect();
        crate::html::write(dir, &report, &counters, &timelines)?;
        eprintln!("HTML report: {}", dir.join("index.html").display());
    }
    pb.finish_and_clear();
    tracing::info!(
        seconds = t0.elapsed().as_secs_f64(),
        "suite `{}` with planner `{}` ({}) done",
        suite.name,
        args.planner,
        mode.tag()
    );
    println!(
        "suite: {}  planner: {}  agents: {}",
        suite.name,
        args.planner,
        if args.reactive {
            "reactive (R)"
        } else {
            "non-reactive (NR)"
        }
    );
    print!("{}", report.table());
    if let Some(path) = &args.report {
        let json = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, json + "\n")
            .with_context(|| format!("writing the report {}", path.display()))?;
    }
    let mut summary = report.summary();
    summary.extra = counters;
    println!("{summary}");
    Ok(())
}

/// Run `vigil dataset`.
pub fn dataset(cfg: &Config, src: &ConfigSource, args: &DatasetArgs) -> Result<()> {
    let suite_name = args.suite.clone().unwrap_or_else(|| args.split.clone());
    let suite = Suite::load(&suite_name, &src.suites_dir())?;
    if suite.split.name() != args.split {
        bail!(
            "--split {}: suite `{}` belongs to split `{}`",
            args.split,
            suite.name,
            suite.split.name()
        );
    }
    if args.scenarios == 0 || args.jobs == 0 || args.stride == 0 || args.shard_size == 0 {
        bail!("--scenarios, --jobs, --stride and --shard-size must be positive");
    }
    if args.no_expert && args.perturb == 0 && !args.dagger {
        bail!("--no-expert without --perturb or --dagger exports nothing");
    }
    let stack = if args.dagger {
        let mut o: Vec<String> = LOCKSTEP_DEADLINES.iter().map(|s| s.to_string()).collect();
        o.push(stack_log_level(false).to_string());
        Some(PlannerChoice::from_name("vigil", src, cfg, &o)?)
    } else {
        None
    };
    let t0 = Instant::now();
    let stats = export(&suite, args, stack.as_ref())?;
    let secs = t0.elapsed().as_secs_f64();
    print!("{}", stats.table());
    println!(
        "wrote {} samples in {} shards to {} from {} scenarios ({:.0} samples/s)",
        stats.samples,
        stats.shards,
        args.out.display(),
        stats.scenarios,
        stats.samples as f64 / secs.max(1e-9)
    );
    Ok(())
}

/// What an export wrote.
#[derive(Debug, Default)]
pub struct ExportStats {
    pub samples: usize,
    pub shards: usize,
    pub scenarios: usize,
    /// Samples per scenario type and source (`Meta::EXPERT`, `PERTURBED`, `DAGGER`).
    pub per_type: std::collections::BTreeMap<&'static str, [usize; 3]>,
}

impl ExportStats {
    /// Samples per scenario type and source, one line per type and a total.
    pub fn table(&self) -> String {
        let mut t = format!(
            "{:<40} {:>8} {:>9} {:>7} {:>8}\n",
            "type", "expert", "perturbed", "dagger", "total"
        );
        let mut all = [0usize; 3];
        for (k, c) in &self.per_type {
            t += &format!(
                "{k:<40} {:>8} {:>9} {:>7} {:>8}\n",
                c[0],
                c[1],
                c[2],
                c.iter().sum::<usize>()
            );
            for (a, b) in all.iter_mut().zip(c) {
                *a += b;
            }
        }
        t += &format!(
            "{:<40} {:>8} {:>9} {:>7} {:>8}\n",
            "total",
            all[0],
            all[1],
            all[2],
            all.iter().sum::<usize>()
        );
        t
    }
}

/// The samples of one scenario: the expert's windows, perturbed forks, and the states `stack`
/// visited relabelled by the expert.
fn scenario_samples(
    scn: &vigil_sim::scenario::Scenario,
    args: &DatasetArgs,
    stack: Option<&mut (dyn Planner + 'static)>,
) -> Result<Vec<vigil_sim::dataset::Sample>> {
    use vigil_sim::{dataset, recovery, scenario::WARMUP_TICKS};
    let windows = dataset::windows_for(scn.log_len(), args.stride);
    let (log, forks) = recovery::forks(scn, &windows, args.perturb);
    let mut out = vec![];
    if !args.no_expert {
        out.extend(dataset::samples(scn, &log, args.stride, args.features));
    }
    out.extend(recovery::fork_samples(scn, &forks, args.features));
    if let Some(planner) = stack {
        let mut seq = 0;
        let opts = RunOptions {
            mode: AgentMode::NonReactive,
            validate: false,
        };
        let rec = vigil_sim::world::run(scn, &log, planner, opts, &mut seq)?;
        // Indexed by log index: the warm-up is the log's, then what the run visited.
        let mut visited = log.ego[..WARMUP_TICKS].to_vec();
        visited.extend(&rec.ego);
        let mut frames = log.frames[..WARMUP_TICKS].to_vec();
        frames.extend(rec.frames);
        out.extend(recovery::relabel(
            scn,
            &log,
            &visited,
            &frames,
            &windows,
            args.features,
        ));
    }
    Ok(out)
}

/// Export samples.
pub fn export(
    suite: &Suite,
    args: &DatasetArgs,
    stack: Option<&PlannerChoice>,
) -> Result<ExportStats> {
    // Round-robin over the suite's types: scenario k is type k mod T, its (k div T)-th.
    let types: Vec<ScenarioType> = {
        let mut t: Vec<ScenarioType> = suite.entries.iter().map(|e| e.kind).collect();
        t.dedup();
        t
    };
    let per_type = suite.entries.len() / types.len().max(1);
    let order: Vec<usize> = (0..args.scenarios.min(suite.entries.len()))
        .map(|k| (k % types.len()) * per_type + k / types.len())
        .collect();
    let target = args.samples.unwrap_or(usize::MAX);
    let windows_per = vigil_sim::dataset::windows_count(suite.ticks, args.stride)
        * (usize::from(!args.no_expert) + args.perturb + usize::from(stack.is_some()));
    let pb = progress((order.len() * windows_per).min(target) as u64, "samples");
    let mut writer = vigil_model::dataset::ShardWriter::new(&args.out, args.shard_size)
        .with_context(|| format!("creating {}", args.out.display()))?
        .with_features(args.features);
    let mut stats = ExportStats::default();
    let mut skipped = 0usize;
    // Stacks start once per chunk and job: larger chunks under --dagger.
    let batch = args.jobs * if stack.is_some() { 32 } else { 4 };
    let job_ids = std::sync::atomic::AtomicUsize::new(0);
    'outer: for chunk in order.chunks(batch) {
        let results = vigil_sim::par::map(
            chunk.len(),
            args.jobs,
            || {
                let id = job_ids.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                (id, None::<Box<dyn Planner>>)
            },
            |(id, planner), k| -> Result<Vec<vigil_sim::dataset::Sample>> {
                guarded(&suite.entries[chunk[k]], || {
                    let scn = suite.scenario(chunk[k])?;
                    let p = match stack {
                        Some(choice) => {
                            if planner.is_none() {
                                *planner = Some(choice.make(*id)?);
                            }
                            planner.as_deref_mut()
                        }
                        None => None,
                    };
                    scenario_samples(&scn, args, p)
                })
            },
        );
        for (k, r) in results.into_iter().enumerate() {
            let samples = match r {
                Ok(s) => s,
                Err(e) => {
                    // Skip it, say which, and go on: one bad scenario must not cost the set.
                    tracing::warn!("skipped: {e:#}");
                    skipped += 1;
                    continue;
                }
            };
            stats.scenarios += 1;
            let kind = suite.entries[chunk[k]].kind.name();
            for s in samples {
                writer.push(&s.input, &s.target, s.meta)?;
                stats.per_type.entry(kind).or_default()[(s.meta.source as usize).min(2)] += 1;
                stats.samples += 1;
                pb.inc(1);
                if stats.samples >= target {
                    break 'outer;
                }
            }
        }
    }
    let (n, shards) = writer.finish()?;
    pb.finish_and_clear();
    debug_assert_eq!(n, stats.samples);
    stats.shards = shards;
    if skipped > 0 {
        tracing::warn!("{skipped} scenarios skipped (see the warnings above)");
    }
    std::fs::write(
        args.out.join("README.md"),
        vigil_sim::dataset::FORMAT_README,
    )
    .with_context(|| format!("writing {}/README.md", args.out.display()))?;
    Ok(stats)
}
