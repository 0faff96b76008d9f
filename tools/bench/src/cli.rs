//! `vigil bench`.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use serde::Serialize;
use vigil_client::{StackClient, StackProcess, vigil_exe};
use vigil_interfaces::config::Config;
use vigil_interfaces::time::now_ns;
use vigil_interfaces::*;

use crate::hist::{Latency, Percentiles};
use crate::procstat::{self, ProcStat};
use crate::transport::{self, TransportReport};
use vigil_worker::realtime;

/// `vigil bench` options.
#[derive(Args, Debug, Clone)]
pub struct BenchArgs {
    /// Scenario suite to take the scene from.
    #[arg(long, default_value = "val")]
    pub suite: String,
    /// Scenario name (e.g. `val/near_multiple_vehicles/003`); default: the densest
    /// near_multiple_vehicles scenario of the suite.
    #[arg(long)]
    pub scenario: Option<String>,
    /// Surrounding vehicles the network must see (copies are added when the scenario has fewer).
    #[arg(long, default_value_t = 32)]
    pub agents: usize,
    /// Replay the expert's recorded drive whatever the stack answers (the vehicle never follows
    /// the stack: its plans drift from the ego and deviation replans inflate the replan
    /// share). By default the ego follows the published trajectory on the simulator's tracker.
    #[arg(long)]
    pub open_loop: bool,
    /// Seconds to run at 10 Hz (600 for a soak).
    #[arg(long, default_value_t = 60.0)]
    pub seconds: f64,
    /// Seconds at the start not measured (page faults, first plans).
    #[arg(long, default_value_t = 3.0)]
    pub warmup: f64,
    /// Cores to pin every process of the stack (and the scene source) to.
    #[arg(long, default_value = "0,1", value_delimiter = ',')]
    pub cores: Vec<usize>,
    /// Run a CPU hog on each core beside the stack.
    #[arg(long)]
    pub load: bool,
    /// Ask for SCHED_FIFO real-time scheduling for the scene source, and start the stack with
    /// `realtime.enabled` (the planner on a core of its own, SCHED_FIFO where permitted;
    /// refused without CAP_SYS_NICE: a message says so).
    #[arg(long)]
    pub rt: bool,
    /// Passes of each network stage timed in the bench process, for the ratio line (0 skips).
    #[arg(long, default_value_t = 200)]
    pub model_runs: usize,
    /// Samples per transport in the iceoryx2-vs-socket measurement (0 skips it).
    #[arg(long, default_value_t = 2000)]
    pub transport_samples: usize,
    /// Seconds between RSS samples of each process (the soak report).
    #[arg(long, default_value_t = 10.0)]
    pub rss_interval: f64,
    /// Write the full report as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Draw latency CDFs and per-stage histograms as PNG.
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
    /// Measure the recorder's cost side by side: after the warm-up, `vigil record` runs in every
    /// other window of `--record-window` seconds (into FILE, FILE.1, …), and the ticks of the
    /// windows with and without it are compared.
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Seconds per window of `--record`.
    #[arg(long, default_value_t = 10.0, value_name = "SECONDS")]
    pub record_window: f64,
    #[arg(long, hide = true)]
    pub transport_peer: Option<String>,
    #[arg(long, hide = true, default_value = "")]
    pub endpoint: String,
    #[arg(long, hide = true, default_value_t = 0)]
    pub count: usize,
}

/// Latencies of one kind of tick.
#[derive(Default)]
struct Stages {
    encoder: Latency,
    monitor: Latency,
    planner: Latency,
    supervisor: Latency,
    e2e: Latency,
}

/// The benchmark report (`--json`).
#[derive(Debug, Serialize)]
pub struct BenchReport {
    pub scenario: String,
    pub agents_min: usize,
    pub agents_max: usize,
    pub seconds: f64,
    pub cores: Vec<usize>,
    pub load: bool,
    /// The ego followed the stack's trajectory (false: `--open-loop` replay).
    pub closed_loop: bool,
    pub realtime: String,
    pub ticks_sent: u64,
    pub ticks_answered: u64,
    pub deadline_misses: u64,
    pub plan_deadline_misses: u64,
    pub verdict_deadline_misses: u64,
    pub snapshot_deadline_misses: u64,
    pub fallback_ticks: u64,
    /// Workers the stack's watchdog replaced during the run, from the supervisor's own report
    /// (nothing is killed on purpose in a bench: each is a worker judged dead or hung).
    pub worker_restarts: std::collections::BTreeMap<String, u64>,
    /// Workers the stack gave up (its report).
    pub workers_given_up: Vec<String>,
    /// Deadline misses of a worker starved of CPU, not killed for it (its report).
    pub starved_misses: u64,
    /// Starved workers killed at their heartbeat timeout (its report).
    pub starvation_kills: u64,
    /// Plans adopted.
    pub replans: u64,
    /// Ticks that sent a plan request (adopted or not), after warm-up.
    pub requests: u64,
    /// Adopted plans by the reason they were requested for.
    pub replans_by_reason: std::collections::BTreeMap<String, u64>,
    pub e2e_tick_p99_ms: f64,
    pub e2e_replan_p99_ms: f64,
    pub ipc_hop_p99_us: f64,
    /// The network's CPU time per pass on this machine, and its GEMM peak (`--model-runs`).
    pub model_cpu: Option<crate::model_cpu::ModelCpu>,
    /// `e2e_tick_p99 / cmp_cpu_p50`: the tick's tail in units of the monitor's own work.
    pub tick_ratio: Option<f64>,
    /// `e2e_replan_p99 / (cmp_cpu_p50 + mpp_cpu_p50)`.
    pub replan_ratio: Option<f64>,
    /// Published → received inside the stack, per topic (ms).
    pub hops: Vec<(String, Percentiles)>,
    pub tick: StageReport,
    pub replan: StageReport,
    pub transport: Option<TransportReport>,
    pub processes: Vec<ProcStat>,
    /// RSS samples `(seconds, [(process, KiB)])` over the run.
    pub rss: Vec<(f64, Vec<(String, u64)>)>,
    /// Growth of each process's RSS from the first sample after warm-up to the last, KiB.
    pub rss_growth_kib: Vec<(String, i64)>,
    /// `--record`: the windows with and without the recorder.
    pub record: Option<crate::record_ab::RecordReport>,
}

/// Per-stage percentiles.
#[derive(Debug, Serialize, Default)]
pub struct StageReport {
    /// Scene published → snapshot out.
    pub encoder: Percentiles,
    /// Snapshot out → verdict out.
    pub monitor: Percentiles,
    /// Plan request → plan out.
    pub planner: Percentiles,
    /// Tick start → active trajectory out (the supervisor's own time, waits included).
    pub supervisor: Percentiles,
    /// Scene published → active trajectory received.
    pub e2e: Percentiles,
}

/// Borrowed view of a tick kind's latencies, for the plot.
pub(crate) struct StagesView<'a> {
    pub encoder: &'a Latency,
    pub monitor: &'a Latency,
    pub planner: &'a Latency,
    pub supervisor: &'a Latency,
    pub e2e: &'a Latency,
}

impl Stages {
    fn view(&self) -> StagesView<'_> {
        StagesView {
            encoder: &self.encoder,
            monitor: &self.monitor,
            planner: &self.planner,
            supervisor: &self.supervisor,
            e2e: &self.e2e,
        }
    }

    fn report(&self) -> StageReport {
        StageReport {
            encoder: self.encoder.percentiles(),
            monitor: self.monitor.percentiles(),
            planner: self.planner.percentiles(),
            supervisor: self.supervisor.percentiles(),
            e2e: self.e2e.percentiles(),
        }
    }
}

fn spin_hogs(cores: &[usize], stop: Arc<AtomicBool>) -> Vec<std::thread::JoinHandle<()>> {
    cores
        .iter()
        .map(|&c| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                // A hog at the bench's SCHED_FIFO would never yield its core (`--load --rt`
                // starved everything, the bench included): load, not a lockup.
                let _ = realtime::set_normal();
                let _ = realtime::pin_to(&[c]);
                let mut x = 1u64;
                while !stop.load(Ordering::Relaxed) {
                    for _ in 0..10_000 {
                        x = x
                            .wrapping_mul(6364136223846793005)
                            .wrapping_add(1442695040888963407);
                    }
                    std::hint::black_box(x);
                }
            })
        })
        .collect()
}

/// Run `vigil bench`.
pub fn bench(
    cfg: &Config,
    config_path: &Path,
    overrides: &[String],
    args: &BenchArgs,
) -> Result<()> {
    if let Some(mode) = &args.transport_peer {
        return transport::peer(mode, &args.endpoint, args.count);
    }
    // NaN fails the range check too.
    if !(args.seconds > 0.0 && args.seconds <= 24.0 * 3600.0) {
        bail!("--seconds {} must be in (0, 86400]", args.seconds);
    }
    let ncpu = std::thread::available_parallelism().map_or(1, |n| n.get());
    if let Some(&c) = args.cores.iter().find(|&&c| c >= ncpu) {
        bail!("--cores: core {c} does not exist (this machine has {ncpu})");
    }
    realtime::pin_to(&args.cores).with_context(|| format!("pinning to cores {:?}", args.cores))?;
    let realtime = if args.rt {
        match realtime::set_fifo(50) {
            Ok(()) => {
                "SCHED_FIFO 50 (source); stack placed per role (realtime.enabled)".to_string()
            }
            Err(e) => {
                eprintln!(
                    "vigil bench: real-time scheduling refused ({e}); it needs root or CAP_SYS_NICE (e.g. `sudo setcap cap_sys_nice+ep target/release/vigil`). Continuing with the normal scheduler."
                );
                format!("refused: {e}")
            }
        }
    } else {
        "off".to_string()
    };
    let exe = vigil_exe();
    let suites_dir = config_path
        .parent()
        .unwrap_or(Path::new("config"))
        .join("suites");
    eprintln!("vigil bench: preparing scenes from suite {} …", args.suite);
    let scenes = crate::source::load(
        &suites_dir,
        &args.suite,
        args.scenario.as_deref(),
        args.agents,
    )?;
    eprintln!(
        "vigil bench: scenario {} ({} ticks, {}–{} surrounding vehicles in range)",
        scenes.name,
        scenes.scenes.len(),
        scenes.agents_min,
        scenes.agents_max
    );

    let transport = if args.transport_samples > 0 {
        eprintln!(
            "vigil bench: transport, {} samples of {} bytes each way …",
            args.transport_samples,
            transport::SAMPLE_BYTES
        );
        Some(transport::measure(
            &exe,
            args.transport_samples,
            Duration::from_micros(500),
        )?)
    } else {
        None
    };

    // The network's work, timed before the stack starts (CPU time of this thread, so a busy
    // machine lengthens it little): the denominator of the ratio line.
    let model_cpu = if args.model_runs > 0 {
        eprintln!(
            "vigil bench: timing backbone, CMP and MPP, {} passes each …",
            args.model_runs
        );
        Some(crate::model_cpu::measure(
            cfg,
            &scenes.scenes,
            args.model_runs,
        )?)
    } else {
        None
    };

    let stop_hogs = Arc::new(AtomicBool::new(false));
    let hogs = if args.load {
        spin_hogs(&args.cores, stop_hogs.clone())
    } else {
        vec![]
    };

    let prefix = format!("bench_{}", std::process::id());
    let mut overrides = overrides.to_vec();
    if args.rt {
        overrides.push("realtime.enabled=true".into());
    }
    let stack_report = std::env::temp_dir().join(format!("{prefix}_report.json"));
    let (mut stack, client) = StackProcess::builder(&exe)
        .config(config_path)
        .overrides(&overrides)
        .prefix(&prefix)
        .report(&stack_report)
        .spawn_ready("bench_source")
        .context("starting the stack")?;
    let sup_pid = stack.pid().context("supervisor pid")?;
    eprintln!(
        "vigil bench: stack running (prefix {prefix}); {} s at 10 Hz{} …",
        args.seconds,
        if args.load { " with load" } else { "" }
    );

    let mut tick = Stages::default();
    let mut replan = Stages::default();
    let mut hop = Latency::default();
    // The in-stack hops: published → received, per topic (the stamps of both ends).
    let mut hops: [(&str, Stage, Stage, Latency); 3] = [
        (
            "scene → encoder",
            Stage::Source,
            Stage::EncoderIn,
            Latency::default(),
        ),
        (
            "snapshot → monitor",
            Stage::EncoderOut,
            Stage::MonitorIn,
            Latency::default(),
        ),
        (
            "request → planner",
            Stage::RequestOut,
            Stage::PlannerIn,
            Latency::default(),
        ),
    ];
    let (mut sent, mut answered, mut requests) = (0u64, 0u64, 0u64);
    let mut report = vigil_client::RunReport::default();
    let mut rss: Vec<(f64, Vec<(String, u64)>)> = Vec::new();
    let t_safe = Duration::from_secs_f64(cfg.scheduling.t_safe);
    let start = Instant::now();
    let total = (args.seconds / cfg.scheduling.t_safe).round() as u64;
    let warm_ticks = (args.warmup / cfg.scheduling.t_safe).round() as u64;
    let mut next_rss = 0.0;
    let n = scenes.scenes.len();
    let mut closed = (!args.open_loop).then(|| crate::source::ClosedLoop::new(&scenes));
    let mut ab = match &args.record {
        Some(file) => {
            if args.record_window.is_nan() || args.record_window < 2.0 {
                bail!(
                    "--record-window {} must be at least 2 s",
                    args.record_window
                );
            }
            let mut rec_args = vec!["--config".to_string(), config_path.display().to_string()];
            for o in &overrides {
                rec_args.push("--set".into());
                rec_args.push(o.clone());
            }
            rec_args.push("--set".into());
            rec_args.push(format!("ipc.prefix={prefix}"));
            let windows = crate::record_ab::Windows {
                warm_ticks,
                window_ticks: (args.record_window / cfg.scheduling.t_safe).round() as u64,
            };
            Some(crate::record_ab::RecordAb::new(
                &exe,
                rec_args,
                file,
                windows,
                args.record_window,
            ))
        }
        None => None,
    };
    // The trajectory the vehicle follows: the newest answer of the current lap.
    let mut steer: Option<Trajectory> = None;
    let mut lap_start = 0u64;
    for k in 0..total {
        if let Some(ab) = &mut ab {
            ab.before_tick(k);
        }
        let release = start + t_safe * k as u32;
        let now = Instant::now();
        if release > now {
            std::thread::sleep(release - now);
        }
        let scene = match &closed {
            Some(c) => c.scene(),
            None => {
                let mut scene = scenes.scenes[k as usize % n].clone();
                scene.episode = (k as usize / n) as u32;
                scene
            }
        };
        let header = Header::new(k, scene.history_time_ns[HISTORY - 1]);
        client.publish(&header, &scene)?;
        sent += 1;
        // Collect answers until the next release.
        let next = start + t_safe * (k + 1) as u32;
        while let Some(a) = client_receive(&client, next)? {
            let t_rx = now_ns();
            let h = *a.user_header();
            let at = *a.payload();
            drop(a);
            answered += 1;
            if h.seq >= lap_start {
                steer = Some(at.trajectory);
            }
            if h.seq < warm_ticks {
                continue;
            }
            report.observe(&at);
            // A tick that sent a plan request is a replan tick whatever became of the plan: one
            // that missed its deadline or was refused is the slowest of them (the answer's
            // `replan_reason` says only whether a plan was adopted).
            let requested = h.at(Stage::RequestOut).is_some();
            if requested {
                requests += 1;
            }
            let st = if requested { &mut replan } else { &mut tick };
            let e2e = h.at(Stage::Source).map(|src| t_rx.saturating_sub(src));
            if let Some(ns) = e2e {
                st.e2e.record_ns(ns);
            }
            if let Some(ab) = &mut ab {
                ab.observe(&h, &at, e2e);
            }
            let rec = |l: &mut Latency, a: Stage, b: Stage| {
                if let Some(d) = h.between(a, b) {
                    l.record_ns(d);
                }
            };
            rec(&mut st.encoder, Stage::Source, Stage::EncoderOut);
            rec(&mut st.monitor, Stage::EncoderOut, Stage::MonitorOut);
            rec(&mut st.planner, Stage::RequestOut, Stage::PlannerOut);
            rec(
                &mut st.supervisor,
                Stage::SupervisorIn,
                Stage::SupervisorOut,
            );
            rec(&mut hop, Stage::Source, Stage::EncoderIn);
            for (_, a, b, l) in hops.iter_mut() {
                rec(l, *a, *b);
            }
        }
        if let Some(c) = &mut closed {
            let lap = c.lap;
            c.advance(steer.as_ref());
            if c.lap != lap {
                steer = None;
                lap_start = k + 1;
            }
        }
        let el = start.elapsed().as_secs_f64();
        if el >= next_rss {
            rss.push((
                el,
                procstat::stack(sup_pid)
                    .into_iter()
                    .map(|p| (p.name, p.rss_kib))
                    .collect(),
            ));
            next_rss += args.rss_interval;
        }
    }
    // Let the last answers arrive (the supervisor keeps publishing stops once the source is
    // silent, so the wait has a fixed end).
    let until = Instant::now() + Duration::from_millis(300);
    while let Some(a) = client_receive(&client, until)? {
        if a.payload().tick + 1 >= sent {
            answered += 1;
        }
    }
    let processes = procstat::stack(sup_pid);
    let record = ab.map(|ab| ab.finish());
    stop_hogs.store(true, Ordering::Relaxed);
    for h in hogs {
        let _ = h.join();
    }
    let status = stack.stop(Duration::from_secs(10));
    if let Some(s) = status
        && !s.success()
    {
        eprintln!("vigil bench: the stack exited with {s}");
    }
    let own = stack.read_report();
    if own.is_none() {
        eprintln!(
            "vigil bench: the stack wrote no run report ({}): its restarts are unknown",
            stack_report.display()
        );
    }
    let _ = std::fs::remove_file(&stack_report);

    let growth = rss_growth(&rss, args.warmup);
    let e2e_tick_p99_ms = tick.e2e.percentiles().p99_ms;
    let e2e_replan_p99_ms = replan.e2e.percentiles().p99_ms;
    let ratio = |num: f64, den: f64| (den > 0.0 && num > 0.0).then(|| num / den);
    let r = BenchReport {
        scenario: scenes.name.clone(),
        agents_min: scenes.agents_min,
        agents_max: scenes.agents_max,
        seconds: args.seconds,
        cores: args.cores.clone(),
        load: args.load,
        closed_loop: !args.open_loop,
        realtime,
        ticks_sent: sent,
        ticks_answered: answered,
        deadline_misses: report.deadline_misses(),
        plan_deadline_misses: report.plan_deadline_misses,
        verdict_deadline_misses: report.verdict_deadline_misses,
        snapshot_deadline_misses: report.snapshot_deadline_misses,
        fallback_ticks: report.fallback_ticks,
        worker_restarts: own.as_ref().map(|o| o.restarts.clone()).unwrap_or_default(),
        starved_misses: own.as_ref().map_or(0, |o| o.starved_misses),
        starvation_kills: own.as_ref().map_or(0, |o| o.starvation_kills),
        workers_given_up: own.map(|o| o.workers_given_up).unwrap_or_default(),
        replans: report.replans_total,
        requests,
        replans_by_reason: report.replans.clone(),
        e2e_tick_p99_ms,
        e2e_replan_p99_ms,
        tick_ratio: model_cpu
            .as_ref()
            .and_then(|m| ratio(e2e_tick_p99_ms, m.cmp.p50_ms)),
        replan_ratio: model_cpu
            .as_ref()
            .and_then(|m| ratio(e2e_replan_p99_ms, m.cmp.p50_ms + m.mpp.p50_ms)),
        model_cpu,
        ipc_hop_p99_us: transport
            .as_ref()
            .map_or(hop.percentiles().p99_ms * 1e3, |t| t.iceoryx2_us.p99),
        hops: hops
            .iter()
            .map(|(n, _, _, l)| (n.to_string(), l.percentiles()))
            .collect(),
        tick: tick.report(),
        replan: replan.report(),
        transport,
        processes,
        rss,
        rss_growth_kib: growth,
        record,
    };
    print_table(&r);
    if let Some(p) = &args.json {
        std::fs::write(p, serde_json::to_string_pretty(&r)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = &args.plot {
        crate::plot::draw(p, &tick.view(), &replan.view(), &r)
            .with_context(|| format!("drawing {}", p.display()))?;
    }
    println!(
        "e2e_tick_p99_ms: {:.2}  e2e_replan_p99_ms: {:.2}  ipc_hop_p99_us: {:.1}  deadline_misses: {}  worker_restarts: {}  tick_ratio: {}  replan_ratio: {}",
        r.e2e_tick_p99_ms,
        r.e2e_replan_p99_ms,
        r.ipc_hop_p99_us,
        r.deadline_misses,
        r.worker_restarts.values().sum::<u64>(),
        opt2(r.tick_ratio),
        opt2(r.replan_ratio)
    );
    Ok(())
}

fn client_receive(
    client: &StackClient,
    until: Instant,
) -> Result<Option<vigil_interfaces::ipc::Received<ActiveTrajectory>>> {
    // `wait_tick` with an impossible tick drains until the deadline; use the raw subscriber.
    Ok(client.receive_active_until(until)?)
}

fn rss_growth(rss: &[(f64, Vec<(String, u64)>)], warmup: f64) -> Vec<(String, i64)> {
    let after: Vec<&(f64, Vec<(String, u64)>)> = rss.iter().filter(|s| s.0 >= warmup).collect();
    let (Some(first), Some(last)) = (after.first(), after.last()) else {
        return vec![];
    };
    first
        .1
        .iter()
        .filter_map(|(name, a)| {
            last.1
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, b)| (name.clone(), *b as i64 - *a as i64))
        })
        .collect()
}

/// A ratio to two decimals, or `-` when it was not measured.
fn opt2(v: Option<f64>) -> String {
    v.map_or("-".to_string(), |v| format!("{v:.2}"))
}

fn row(name: &str, p: &Percentiles) {
    println!(
        "  {name:<28} {:>7.2} {:>7.2} {:>7.2} {:>8.2} {:>7.2} {:>7}",
        p.p50_ms, p.p90_ms, p.p99_ms, p.p999_ms, p.max_ms, p.count
    );
}

fn print_table(r: &BenchReport) {
    println!(
        "vigil bench — {} ({}–{} SVs), {}, {} s, cores {:?}, load {}, realtime {}",
        r.scenario,
        r.agents_min,
        r.agents_max,
        if r.closed_loop {
            "closed loop"
        } else {
            "open loop (the expert's drive replayed)"
        },
        r.seconds,
        r.cores,
        r.load,
        r.realtime
    );
    for (title, s) in [
        ("ticks without a plan request", &r.tick),
        ("ticks with a plan request (adopted or not)", &r.replan),
    ] {
        println!("{title} (ms):");
        println!(
            "  {:<28} {:>7} {:>7} {:>7} {:>8} {:>7} {:>7}",
            "stage", "p50", "p90", "p99", "p99.9", "max", "n"
        );
        row("scene in → snapshot out", &s.encoder);
        row("snapshot → verdict", &s.monitor);
        row("plan request → plan", &s.planner);
        row("tick → active trajectory", &s.supervisor);
        row("end to end", &s.e2e);
    }
    println!("hops inside the stack, published → received (µs):");
    for (name, p) in &r.hops {
        println!(
            "  {name:<28} {:>7.1} {:>7.1} {:>7.1} {:>8.1} {:>7.1} {:>7}",
            p.p50_ms * 1e3,
            p.p90_ms * 1e3,
            p.p99_ms * 1e3,
            p.p999_ms * 1e3,
            p.max_ms * 1e3,
            p.count
        );
    }
    if let Some(t) = &r.transport {
        println!("transport, one hop of {} bytes (µs):", t.bytes);
        for (name, p) in [
            ("iceoryx2 (zero copy)", &t.iceoryx2_us),
            ("unix domain socket", &t.uds_us),
        ] {
            println!(
                "  {name:<28} {:>7.1} {:>7.1} {:>7.1} {:>8.1} {:>7.1} {:>7}",
                p.p50, p.p90, p.p99, p.p999, p.max, p.count
            );
        }
        if t.iceoryx2_us.p50 > 0.0 {
            println!(
                "  socket / iceoryx2 at p50: {:.1}×",
                t.uds_us.p50 / t.iceoryx2_us.p50
            );
        }
    }
    println!(
        "ticks: sent {} answered {}  replans {}  fallback ticks {}  deadline misses {} (snapshot {}, verdict {}, plan {})",
        r.ticks_sent,
        r.ticks_answered,
        r.replans,
        r.fallback_ticks,
        r.deadline_misses,
        r.snapshot_deadline_misses,
        r.verdict_deadline_misses,
        r.plan_deadline_misses
    );
    let restarts: Vec<String> = r
        .worker_restarts
        .iter()
        .map(|(k, n)| format!("{k} {n}"))
        .collect();
    println!(
        "workers replaced by the watchdog: {} ({}){}",
        r.worker_restarts.values().sum::<u64>(),
        if restarts.is_empty() {
            "none".to_string()
        } else {
            restarts.join(", ")
        },
        if r.workers_given_up.is_empty() {
            String::new()
        } else {
            format!("; given up: {}", r.workers_given_up.join(", "))
        }
    );
    println!(
        "starved of CPU: {} deadline misses not killed for it, {} killed at the heartbeat timeout (not counted toward the restart limit)",
        r.starved_misses, r.starvation_kills
    );
    let reasons: Vec<String> = r
        .replans_by_reason
        .iter()
        .map(|(k, n)| format!("{k} {n}"))
        .collect();
    println!(
        "plan requests {}  adopted by reason: {}",
        r.requests,
        reasons.join(", ")
    );
    if let Some(m) = &r.model_cpu {
        println!(
            "network, CPU time per pass on one thread (ms; GEMM peak {:.1} GFLOP/s):",
            m.gemm_peak_gflops
        );
        for (name, p) in [
            ("backbone (encoder)", &m.backbone),
            ("CMP (monitor)", &m.cmp),
            ("MPP (planner)", &m.mpp),
            ("selection (planner)", &m.selection),
        ] {
            row(name, p);
        }
        println!(
            "  CMP decodes {} of {} chunks; tick p99 / CMP p50 = {}, replan p99 / (CMP + MPP) p50 = {}",
            m.cmp_chunks,
            CHUNKS,
            opt2(r.tick_ratio),
            opt2(r.replan_ratio)
        );
        // The tick's critical path also runs the backbone (encoder) before the CMP: the part of
        // the tail that is neither is transport and scheduling.
        let work = m.backbone.p50_ms + m.cmp.p50_ms;
        if work > 0.0 {
            println!(
                "  the tick's model work (backbone + CMP) p50 {:.2} ms; tick p99 / that = {:.2}",
                work,
                r.e2e_tick_p99_ms / work
            );
        }
    }
    if let Some(a) = &r.record {
        println!(
            "recorder side by side, end to end (ms), windows of {} s:",
            a.window_s
        );
        println!(
            "  {:<28} {:>7} {:>7} {:>7} {:>8} {:>7} {:>7}",
            "", "p50", "p90", "p99", "p99.9", "max", "n"
        );
        row("ticks, recorder off", &a.off.tick);
        row("ticks, recorder on", &a.on.tick);
        row("plan requests, recorder off", &a.off.replan);
        row("plan requests, recorder on", &a.on.replan);
        println!(
            "  tick p99 {:+.2} ms, replan p99 {:+.2} ms with the recorder; deadline misses off {} of {} / on {} of {}",
            a.tick_p99_delta_ms,
            a.replan_p99_delta_ms,
            a.off.deadline_misses,
            a.off.ticks,
            a.on.deadline_misses,
            a.on.ticks
        );
        println!(
            "  recorded {:.2} MB in {:.1} s: {:.1} MB per minute ({} files)",
            a.recorded_bytes as f64 / 1e6,
            a.recorded_seconds,
            a.mb_per_minute,
            a.files.len()
        );
    }
    println!("processes:");
    for p in &r.processes {
        println!(
            "  {:<12} pid {:>7}  cpu {:>7.2} s  rss {:>7} KiB  peak {:>7} KiB",
            p.name, p.pid, p.cpu_s, p.rss_kib, p.peak_rss_kib
        );
    }
    if !r.rss_growth_kib.is_empty() {
        let g: Vec<String> = r
            .rss_growth_kib
            .iter()
            .map(|(n, d)| format!("{n} {d:+} KiB"))
            .collect();
        println!("rss growth after warm-up: {}", g.join(", "));
    }
}
