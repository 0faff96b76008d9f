//! `vigil ablation`: the paper's ablations on our suite, through the real stack.
//!
//! - Tables 1 and 2: `T_plan ∈ {0.1, 2} s × α ∈ {0, 10} × monitor prediction ∈ {MPP, CMP}`,
//!   NR and R, next to `fixed` scheduling at 0.1 s (replan every tick, no monitor) and the
//!   `expert` and `log` baselines; composite per scenario type and overall.
//! - Fig. 4: the composite and the collision and off-road rates over
//!   `T_plan ∈ {0.1, 0.5, 1, 2, 3, 4} s`, with the CMP safety monitor and without it
//!   (`monitor.enabled = false`), as a PNG.
//! - Table 3: the monitor's prediction error (SV ADE/FDE against what the agents did) and the
//!   collision / off-road rates with MPP against CMP monitoring.
//! - Selection: `planner.selection = guarded` against `paper` at `T_plan ∈ {0.1, 2} s`
//!   (`--selection-t-plan`), with the CMP monitor and without it, with the share of adopted
//!   plans that were a learned mode.
//!
//! The paper's tables (1–3, Fig. 4) run with the paper's selection rule so they stay
//! reproducible; `--tables` picks which are produced.
//!
//! Output is Markdown (stdout and `DIR/ablation.md`, with the commit and config it came from),
//! `DIR/ablation.json` and `DIR/tplan.png`.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use plotters::prelude::*;
use serde::Serialize;
use vigil_interfaces::config::Config;

use crate::cli::{ConfigSource, LOCKSTEP_DEADLINES, PlannerChoice, progress, run_suite};
use crate::report::Report;
use vigil_sim::scenario::ScenarioType;
use vigil_sim::suite::Suite;
use vigil_sim::world::AgentMode;

/// Arguments of `vigil ablation`.
#[derive(Debug, Args)]
pub struct AblationArgs {
    /// Scenario suite.
    #[arg(long, default_value = "val")]
    pub suite: String,
    /// Only these scenario types (repeatable).
    #[arg(long = "type", value_name = "TYPE")]
    pub types: Vec<String>,
    /// Only the first N scenarios (after the type filter) — for a quick look.
    #[arg(long, value_name = "N")]
    pub limit: Option<usize>,
    /// Stacks run in parallel.
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// Output directory.
    #[arg(long, default_value = "out/ablation")]
    pub out: PathBuf,
    /// T_plan values of the Fig. 4 sweep, seconds.
    #[arg(long, value_delimiter = ',', default_value = "0.1,0.5,1,2,3,4")]
    pub sweep: Vec<f64>,
    /// Which tables to produce: `paper` (Tables 1–3, the paper's selection rule), `selection`
    /// (guarded against paper selection, with and without the monitor), `sweep` (Fig. 4).
    #[arg(long, value_delimiter = ',', default_value = "paper,selection,sweep")]
    pub tables: Vec<Table>,
    /// T_plan values of the selection table, seconds.
    #[arg(long, value_delimiter = ',', default_value = "0.1,2")]
    pub selection_t_plan: Vec<f64>,
}

/// A table of `vigil ablation`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Table {
    Paper,
    Selection,
    Sweep,
}

/// One configuration of the stack (or a baseline).
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Serialize)]
struct Variant {
    /// `vigil`, `expert` or `log`.
    planner: String,
    /// `adaptive` or `fixed`.
    scheduling: String,
    /// T_plan in milliseconds (an integer key).
    t_plan_ms: u32,
    /// α × 10 (an integer key).
    alpha_x10: u32,
    /// `cmp`, `mpp` or `none` (no monitor).
    monitor: String,
    /// `planner.selection`: `paper` (the paper's rule) or `guarded`; `-` for baselines.
    selection: String,
}

impl Variant {
    /// A stack with the paper's selection rule (the paper's tables).
    fn stack(scheduling: &str, t_plan: f64, alpha: f64, monitor: &str) -> Self {
        Self::with_selection(scheduling, t_plan, alpha, monitor, "paper")
    }
    fn with_selection(
        scheduling: &str,
        t_plan: f64,
        alpha: f64,
        monitor: &str,
        selection: &str,
    ) -> Self {
        Self {
            planner: "vigil".into(),
            scheduling: scheduling.into(),
            t_plan_ms: (t_plan * 1000.0).round() as u32,
            alpha_x10: (alpha * 10.0).round() as u32,
            monitor: monitor.into(),
            selection: selection.into(),
        }
    }
    fn baseline(name: &str) -> Self {
        Self {
            planner: name.into(),
            scheduling: "-".into(),
            t_plan_ms: 0,
            alpha_x10: 0,
            monitor: "-".into(),
            selection: "-".into(),
        }
    }
    fn t_plan(&self) -> f64 {
        self.t_plan_ms as f64 / 1000.0
    }
    fn alpha(&self) -> f64 {
        self.alpha_x10 as f64 / 10.0
    }
    fn overrides(&self) -> Vec<String> {
        let mut o = vec![
            format!("scheduling.mode={}", self.scheduling),
            format!("scheduling.t_plan={}", self.t_plan()),
            format!("planner.alpha={}", self.alpha()),
            format!("planner.selection={}", self.selection),
        ];
        match self.monitor.as_str() {
            "none" => o.push("monitor.enabled=false".into()),
            m => {
                o.push("monitor.enabled=true".into());
                o.push(format!("monitor.prediction={m}"));
            }
        }
        o
    }
    fn label(&self) -> String {
        if self.planner != "vigil" {
            return format!("`{}`", self.planner);
        }
        let monitor = match self.monitor.as_str() {
            "none" => "no monitor".to_string(),
            m => format!("{} monitor", m.to_uppercase()),
        };
        format!(
            "{} T_plan={} s α={} {}{}",
            self.scheduling,
            self.t_plan(),
            self.alpha(),
            monitor,
            if self.selection == "paper" {
                String::new()
            } else {
                format!(", {} selection", self.selection)
            }
        )
    }
}

/// What one run gave.
#[derive(Debug, Clone, Serialize)]
struct Outcome {
    variant: Variant,
    agents: &'static str,
    report: Report,
    counters: Vec<(String, u64)>,
    seconds: f64,
}

impl Outcome {
    fn counter(&self, name: &str) -> u64 {
        self.counters
            .iter()
            .find(|c| c.0 == name)
            .map_or(0, |c| c.1)
    }
    fn rate(&self, n: usize) -> f64 {
        100.0 * n as f64 / self.report.overall.scenarios.max(1) as f64
    }
    /// Share of the adopted plans whose chosen candidate was one of the network's modes, %.
    fn learned_share(&self) -> Option<f64> {
        let (l, r) = (self.counter("plans_learned"), self.counter("plans_rule"));
        (l + r > 0).then(|| 100.0 * l as f64 / (l + r) as f64)
    }
    fn monitor_error(&self) -> (Option<f64>, Option<f64>) {
        let mean = |f: &dyn Fn(&crate::report::ScenarioReport) -> Option<f64>| {
            let v: Vec<f64> = self.report.scenarios.iter().filter_map(f).collect();
            (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
        };
        (mean(&|s| s.monitor_ade_m), mean(&|s| s.monitor_fde_m))
    }
}

/// Run `vigil ablation`.
pub fn ablation(cfg: &Config, src: &ConfigSource, args: &AblationArgs) -> Result<()> {
    if args.jobs == 0 {
        bail!("--jobs 0: need at least one worker");
    }
    for (flag, values) in [
        ("--sweep", &args.sweep),
        ("--selection-t-plan", &args.selection_t_plan),
    ] {
        if values.is_empty() || values.iter().any(|t| !(t.is_finite() && *t > 0.0)) {
            bail!("{flag}: T_plan values must be positive seconds");
        }
    }
    if args.tables.is_empty() {
        bail!("--tables: name at least one of paper, selection, sweep");
    }
    let suite = Suite::load(&args.suite, &src.suites_dir())?;
    let selected = suite.select(&args.types, args.limit)?;
    let want = |t: Table| args.tables.contains(&t);
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;

    // Every variant once, for NR and R where a table needs both.
    let mut both: Vec<Variant> = vec![];
    if want(Table::Paper) {
        both.extend([
            Variant::baseline("log"),
            Variant::baseline("expert"),
            Variant::stack("fixed", 0.1, 10.0, "none"),
        ]);
        for t in [0.1, 2.0] {
            for alpha in [0.0, 10.0] {
                for m in ["mpp", "cmp"] {
                    both.push(Variant::stack("adaptive", t, alpha, m));
                }
            }
        }
    }
    // Guarded against paper selection (issue 13), with and without the monitor.
    let mut selection: Vec<Variant> = vec![];
    if want(Table::Selection) {
        for &t in &args.selection_t_plan {
            for s in ["guarded", "paper"] {
                for m in ["cmp", "none"] {
                    selection.push(Variant::with_selection("adaptive", t, 10.0, m, s));
                }
            }
        }
    }
    // The per-type tables' columns: every variant run for NR and R.
    let mut columns = both.clone();
    for v in &selection {
        if !columns.contains(v) {
            columns.push(v.clone());
        }
    }
    let mut nr_only: Vec<Variant> = vec![];
    if want(Table::Sweep) {
        for &t in &args.sweep {
            for m in ["cmp", "none"] {
                let v = Variant::stack("adaptive", t, 10.0, m);
                if !columns.contains(&v) && !nr_only.contains(&v) {
                    nr_only.push(v);
                }
            }
        }
    }
    let mut runs: Vec<(Variant, AgentMode)> = vec![];
    for v in &columns {
        runs.push((v.clone(), AgentMode::NonReactive));
        runs.push((v.clone(), AgentMode::Reactive));
    }
    for v in &nr_only {
        runs.push((v.clone(), AgentMode::NonReactive));
    }

    // The commit is read now: the tree may change while a long run goes on.
    let commit = commit_id();
    let t0 = Instant::now();
    let pb = progress((runs.len() * selected.len()) as u64, "scenarios");
    let mut outcomes: BTreeMap<(Variant, &'static str), Outcome> = BTreeMap::new();
    let lockstep: Vec<String> = LOCKSTEP_DEADLINES.iter().map(|s| s.to_string()).collect();
    for (k, (v, mode)) in runs.iter().enumerate() {
        pb.set_message(format!("{} {}", v.label(), mode.tag()));
        let line = format!(
            "run {}/{}: {} ({}) at {:.0} s",
            k + 1,
            runs.len(),
            v.label(),
            mode.tag().to_uppercase(),
            t0.elapsed().as_secs_f64()
        );
        // Without a terminal the bar is hidden: progress goes to stderr as lines instead.
        if pb.is_hidden() {
            eprintln!("{line}")
        } else {
            pb.println(line)
        }
        let choice = if v.planner == "vigil" {
            let mut o = lockstep.clone();
            o.extend(v.overrides());
            match PlannerChoice::from_name("vigil", src, cfg, &o)? {
                PlannerChoice::Vigil(mut spec) => {
                    // One prefix per run: a run's stacks never meet the last run's leftovers.
                    spec.prefix = format!("{}r{k}", spec.prefix);
                    PlannerChoice::Vigil(spec)
                }
                c => c,
            }
        } else {
            PlannerChoice::from_name(&v.planner, src, cfg, &[])?
        };
        let t = Instant::now();
        let (report, counters) = run_suite(
            &suite,
            &selected,
            &choice,
            *mode,
            args.jobs,
            false,
            None,
            Some(&pb),
        )
        .with_context(|| format!("ablation run {}", v.label()))?;
        let tag = mode.tag();
        outcomes.insert(
            (v.clone(), tag),
            Outcome {
                variant: v.clone(),
                agents: tag,
                report,
                counters,
                seconds: t.elapsed().as_secs_f64(),
            },
        );
    }
    pb.finish_and_clear();
    let wall = t0.elapsed().as_secs_f64();

    let get = |v: &Variant, tag: &str| {
        outcomes
            .iter()
            .find(|((vv, t), _)| vv == v && *t == tag)
            .map(|(_, o)| o)
    };
    let mut md = String::new();
    md.push_str(&header(
        &commit,
        src,
        &suite.name,
        selected.len(),
        wall,
        args,
    ));

    // One table row: NR and R outcome, then the stack's counters over NR.
    let table_row = |v: &Variant| {
        let (nr, r) = (get(v, "nr"), get(v, "r"));
        let cell = |o: Option<&Outcome>| {
            o.map_or("–".into(), |o| format!("{:.2}", o.report.overall.score))
        };
        let n = |o: Option<&Outcome>, f: &dyn Fn(&Outcome) -> usize| {
            o.map_or("–".into(), |o| f(o).to_string())
        };
        let counter = |name: &str| match nr {
            Some(o) if v.planner == "vigil" => o.counter(name).to_string(),
            _ => "–".into(),
        };
        format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            v.label(),
            cell(nr),
            n(nr, &|o| o.report.overall.collisions),
            n(nr, &|o| o.report.overall.offroad),
            cell(r),
            n(r, &|o| o.report.overall.collisions),
            n(r, &|o| o.report.overall.offroad),
            counter("replans"),
            counter("fallbacks"),
            nr.and_then(Outcome::learned_share)
                .map_or("–".into(), |x| format!("{x:.0}")),
        )
    };
    const HEAD: &str = "| planner | NR composite | NR coll. | NR off-road | R composite | R coll. | R off-road | replans NR | fallbacks NR | learned mode chosen NR (%) |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";

    // Tables 1 and 2, then the selection table.
    for (title, variants) in [
        (
            "Scheduling, TTC penalty and monitor prediction (paper Tables 1–2; the paper's selection rule)",
            &both,
        ),
        (
            "Guarded against paper selection, with and without the monitor (adaptive, α = 10; monitor CMP)",
            &selection,
        ),
    ] {
        if variants.is_empty() {
            continue;
        }
        md.push_str(&format!("\n#### {title}\n\n"));
        md.push_str(HEAD);
        for v in variants {
            md.push_str(&table_row(v));
        }
    }
    for tag in ["nr", "r"] {
        if columns.is_empty() {
            break;
        }
        md.push_str(&format!(
            "\n#### Composite per scenario type ({})\n\n",
            tag.to_uppercase()
        ));
        md.push_str("| type |");
        for v in &columns {
            md.push_str(&format!(" {} |", short(v)));
        }
        md.push_str("\n|---|");
        md.push_str(&"---:|".repeat(columns.len()));
        md.push('\n');
        for ty in ScenarioType::ALL {
            let mut row = format!("| {} |", ty.name());
            let mut any = false;
            for v in &columns {
                let s = get(v, tag)
                    .and_then(|o| o.report.per_type.iter().find(|s| s.group == ty.name()));
                any |= s.is_some();
                row.push_str(&s.map_or(" – |".into(), |s| format!(" {:.1} |", s.score)));
            }
            if any {
                md.push_str(&row);
                md.push('\n');
            }
        }
        let mut row = "| **average** |".to_string();
        for v in &columns {
            row.push_str(&get(v, tag).map_or(" – |".into(), |o| {
                format!(" **{:.1}** |", o.report.overall.score)
            }));
        }
        md.push_str(&row);
        md.push('\n');
    }

    // Table 3.
    if want(Table::Paper) {
        md.push_str(
        "\n#### Prediction type of the monitor (paper Table 3; adaptive, T_plan = 2 s, α = 10)\n\n",
    );
        md.push_str("| monitor | agents | SV ADE (m) | SV FDE (m) | collision rate (%) | off-road rate (%) | composite |\n|---|---|---:|---:|---:|---:|---:|\n");
        for m in ["mpp", "cmp"] {
            for tag in ["nr", "r"] {
                if let Some(o) = get(&Variant::stack("adaptive", 2.0, 10.0, m), tag) {
                    let (ade, fde) = o.monitor_error();
                    let f = |x: Option<f64>| x.map_or("–".into(), |x| format!("{x:.3}"));
                    md.push_str(&format!(
                        "| {} | {} | {} | {} | {:.1} | {:.1} | {:.2} |\n",
                        m.to_uppercase(),
                        tag.to_uppercase(),
                        f(ade),
                        f(fde),
                        o.rate(o.report.overall.collisions),
                        o.rate(o.report.overall.offroad),
                        o.report.overall.score
                    ));
                }
            }
        }
    }

    // Fig. 4.
    if want(Table::Sweep) {
        let mut sweep: Vec<(f64, &Outcome, &Outcome)> = vec![];
        for &t in &args.sweep {
            if let (Some(a), Some(b)) = (
                get(&Variant::stack("adaptive", t, 10.0, "cmp"), "nr"),
                get(&Variant::stack("adaptive", t, 10.0, "none"), "nr"),
            ) {
                sweep.push((t, a, b));
            }
        }
        md.push_str(
            "\n#### T_plan with and without the safety monitor (paper Fig. 4; NR, α = 10, CMP)\n\n",
        );
        md.push_str("| T_plan (s) | composite, monitor | composite, none | collision %, monitor | collision %, none | off-road %, monitor | off-road %, none | replans, monitor | replans, none |\n|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
        for (t, a, b) in &sweep {
            md.push_str(&format!(
                "| {t} | {:.2} | {:.2} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {} |\n",
                a.report.overall.score,
                b.report.overall.score,
                a.rate(a.report.overall.collisions),
                b.rate(b.report.overall.collisions),
                a.rate(a.report.overall.offroad),
                b.rate(b.report.overall.offroad),
                a.counter("replans"),
                b.counter("replans"),
            ));
        }
        let png = args.out.join("tplan.png");
        plot_sweep(&png, &sweep).with_context(|| format!("drawing {}", png.display()))?;
        md.push_str("\n![T_plan sweep](tplan.png)\n");
    }

    print!("{md}");
    std::fs::write(args.out.join("ablation.md"), &md)
        .with_context(|| format!("writing {}", args.out.join("ablation.md").display()))?;
    let all: Vec<&Outcome> = outcomes.values().collect();
    std::fs::write(
        args.out.join("ablation.json"),
        serde_json::to_string_pretty(&all)? + "\n",
    )
    .with_context(|| format!("writing {}", args.out.join("ablation.json").display()))?;
    println!(
        "runs: {}  scenarios: {}  wall_s: {:.0}",
        runs.len(),
        selected.len(),
        wall
    );
    Ok(())
}

fn short(v: &Variant) -> String {
    if v.planner != "vigil" {
        return v.planner.clone();
    }
    if v.scheduling == "fixed" {
        return format!("fixed {}", v.t_plan());
    }
    let sel = if v.selection == "paper" { "" } else { " G" };
    format!(
        "{} α{} {}{sel}",
        v.t_plan(),
        v.alpha(),
        v.monitor.to_uppercase()
    )
}

/// The short commit id, noting uncommitted changes.
fn commit_id() -> String {
    let commit = std::process::Command::new("git")
        .args(["rev-parse", "--short", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".into());
    let dirty = std::process::Command::new("git")
        .args(["status", "--porcelain", "--untracked-files=no"])
        .output()
        .ok()
        .is_some_and(|o| !o.stdout.is_empty());
    if dirty {
        format!("`{commit}` (with uncommitted changes)")
    } else {
        format!("`{commit}`")
    }
}

fn header(
    commit: &str,
    src: &ConfigSource,
    suite: &str,
    scenarios: usize,
    wall: f64,
    args: &AblationArgs,
) -> String {
    let mut cmd = format!("vigil ablation --suite {suite}");
    if let Some(l) = args.limit {
        cmd.push_str(&format!(" --limit {l}"));
    }
    if args.selection_t_plan != [0.1, 2.0] {
        let t: Vec<String> = args
            .selection_t_plan
            .iter()
            .map(|t| t.to_string())
            .collect();
        cmd.push_str(&format!(" --selection-t-plan {}", t.join(",")));
    }
    if args.tables.len() < 3 {
        let t: Vec<String> = args
            .tables
            .iter()
            .map(|t| format!("{t:?}").to_lowercase())
            .collect();
        cmd.push_str(&format!(" --tables {}", t.join(",")));
    }
    for t in &args.types {
        cmd.push_str(&format!(" --type {t}"));
    }
    format!(
        "### Ablations on `{suite}` ({scenarios} scenarios)\n\nProduced by `{cmd}` at commit {commit} with `{}`{}; {} stacks in parallel; wall time {:.0} s on this machine.\n",
        src.path.display(),
        if src.overrides.is_empty() {
            String::new()
        } else {
            format!(" and `--set {}`", src.overrides.join(" --set "))
        },
        args.jobs,
        wall
    )
}

/// Composite, collision rate and off-road rate over T_plan, with and without the monitor.
fn plot_sweep(path: &std::path::Path, sweep: &[(f64, &Outcome, &Outcome)]) -> Result<()> {
    let root = BitMapBackend::new(path, (1200, 400)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((1, 3));
    let t_max = sweep.iter().map(|s| s.0).fold(0.5, f64::max) * 1.05;
    type Metric = Box<dyn Fn(&Outcome) -> f64>;
    let series: [(&str, Metric); 3] = [
        ("composite", Box::new(|o: &Outcome| o.report.overall.score)),
        (
            "collision rate (%)",
            Box::new(|o: &Outcome| o.rate(o.report.overall.collisions)),
        ),
        (
            "off-road rate (%)",
            Box::new(|o: &Outcome| o.rate(o.report.overall.offroad)),
        ),
    ];
    for (panel, (name, f)) in panels.iter().zip(series.iter()) {
        let y_max = sweep
            .iter()
            .flat_map(|s| [f(s.1), f(s.2)])
            .fold(1.0, f64::max)
            * 1.1;
        let mut chart = ChartBuilder::on(panel)
            .caption(*name, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d(0.0..t_max, 0.0..y_max)?;
        chart.configure_mesh().x_desc("T_plan (s)").draw()?;
        for (label, pick, color) in [("CMP monitor", 0usize, BLUE), ("no monitor", 1usize, RED)] {
            let pts: Vec<(f64, f64)> = sweep
                .iter()
                .map(|s| (s.0, f(if pick == 0 { s.1 } else { s.2 })))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 15, y)], color.stroke_width(2))
                });
            chart.draw_series(pts.iter().map(|p| Circle::new(*p, 4, color.filled())))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}
