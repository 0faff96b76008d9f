//! `vigil record` and `vigil replay`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Args;
use sha2::Digest;
use vigil_client::{ConfigSource, LOCKSTEP_DEADLINES, StackProcess};
use vigil_interfaces::config::Config;
use vigil_interfaces::ipc::Ipc;
use vigil_worker::Shutdown;

use crate::read::read;
use crate::recorder::{RecordOptions, RecordStats, record as record_run, wall_ns};
use crate::replay::{ReplayOutcome, replay as replay_run};
use crate::topics::Topic;

/// What `vigil record` prints on stdout once it is subscribed to every topic (`vigil run
/// --record` waits for it before it starts the stack, so the first tick is recorded).
pub const READY_LINE: &str = "vigil-record ready";

/// `vigil record` options.
#[derive(Args, Debug, Clone)]
pub struct RecordArgs {
    /// The MCAP file to write (replaced if it exists); optional with `--foxglove`.
    #[arg(value_name = "FILE", required_unless_present = "foxglove")]
    pub file: Option<PathBuf>,
    /// Also serve the views live over the Foxglove WebSocket protocol on this port of
    /// localhost (0: any free port, printed in the log).
    #[arg(long, value_name = "PORT")]
    pub foxglove: Option<u16>,
    /// Close a chunk at least every MS milliseconds: the most a crash of the recorder loses.
    #[arg(long, default_value_t = 1000, value_name = "MS")]
    pub flush_ms: u64,
    /// Buffers between the subscribers and the writer thread (each holds one message of up to
    /// ~66 kB); when all are in use a message is dropped and counted, never waited for.
    #[arg(long, default_value_t = 128, value_name = "N")]
    pub buffers: usize,
    /// Ring mode: keep only the last SECONDS of the run, in segments of `--segment-seconds`
    /// (FILE.0.mcap, FILE.1.mcap, …; older ones deleted); a fallback or a worker failure keeps
    /// the segment it falls in and its two neighbours (renamed FILE.N.frozen.mcap).
    #[arg(long, value_name = "SECONDS", requires = "file")]
    pub ring_seconds: Option<f64>,
    /// Length of a ring segment.
    #[arg(long, default_value_t = 60.0, value_name = "SECONDS")]
    pub segment_seconds: f64,
    /// Record at the normal scheduler's default priority instead of nice 19.
    #[arg(long)]
    pub normal_priority: bool,
}

/// `vigil replay` options.
#[derive(Args, Debug, Clone)]
pub struct ReplayArgs {
    /// A recording (`vigil run --record`, `vigil sim --record`, `vigil record`).
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
    /// Start the stack with this command's `--config`/`--set` instead of the configuration
    /// recorded in the file.
    #[arg(long)]
    pub current_config: bool,
    /// How long one tick may take before the replay fails.
    #[arg(long, default_value_t = 30_000, value_name = "MS")]
    pub tick_timeout_ms: u64,
}

fn sha256_of(path: &Path) -> String {
    match std::fs::read(path) {
        Ok(b) => format!("{:x}", sha2::Sha256::digest(&b)),
        Err(e) => format!("unreadable: {e}"),
    }
}

/// The run's metadata: what the recording was made with.
pub fn run_metadata(cfg: &Config) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert("vigil_version".into(), env!("CARGO_PKG_VERSION").into());
    m.insert("prefix".into(), cfg.ipc.prefix.clone());
    // The model's directory made absolute: a replay writes this config elsewhere.
    let mut cfg = cfg.clone();
    if let Ok(abs) = std::path::absolute(&cfg.model.path) {
        cfg.model.path = abs;
    }
    m.insert(
        "config".into(),
        toml::to_string(&cfg).unwrap_or_else(|e| format!("not serialisable: {e}")),
    );
    m.insert("model_path".into(), cfg.model.path.display().to_string());
    for f in ["model.safetensors", "model.json"] {
        m.insert(format!("sha256 {f}"), sha256_of(&cfg.model.path.join(f)));
    }
    m.insert("recorder_pid".into(), std::process::id().to_string());
    m.insert("started_unix_ns".into(), wall_ns().to_string());
    m
}

/// Run `vigil record` until Ctrl-C / SIGTERM (or the parent's death under `vigil run --record`).
pub fn record(cfg: &Config, args: &RecordArgs, shutdown: &Shutdown) -> Result<RecordStats> {
    if args.flush_ms == 0 {
        bail!("--flush-ms 0: a chunk needs some time to fill; use at least 1");
    }
    // Below everything of the stack, whatever its placement: the recorder runs while the stack
    // sleeps (a tick takes a few ms of the 100, so there is plenty of time), and its bursts of
    // copying and compressing do not land on a core in the middle of a tick.
    if !args.normal_priority
        && let Err(e) = vigil_worker::realtime::set_background()
    {
        tracing::warn!("nice 19 refused ({e}); recording at normal priority");
    }
    let ipc = Ipc::new(&cfg.ipc.prefix)?;
    let mut opts = RecordOptions::new(args.file.clone());
    if let Some(keep) = args.ring_seconds {
        let ok = |v: f64| v.is_finite() && v > 0.0 && v <= 7.0 * 86_400.0;
        if !ok(keep) || !ok(args.segment_seconds) {
            bail!(
                "--ring-seconds {keep} / --segment-seconds {}: both must be in (0, 604800]",
                args.segment_seconds
            );
        }
        opts.ring = Some(crate::ring::RingOptions {
            keep: Duration::from_secs_f64(keep),
            segment: Duration::from_secs_f64(args.segment_seconds),
        });
    }
    opts.live = args.foxglove.map(|p| ("127.0.0.1".to_string(), p));
    opts.flush_every = Duration::from_millis(args.flush_ms);
    opts.buffers = args.buffers;
    let stats = record_run(&ipc, run_metadata(cfg), &opts, shutdown, || {
        use std::io::Write;
        let mut out = std::io::stdout();
        let _ = writeln!(out, "{READY_LINE}");
        let _ = out.flush();
    });
    let stats = match stats {
        Ok(s) => s,
        Err(crate::recorder::RecordError::Write(e)) if e.is_disk_full() => {
            return Err(e).context(
                "recording stopped: the disk is full (what was written before is readable; \
                 the stack drives on)",
            );
        }
        Err(e) => return Err(e).context("recording stopped (the stack drives on)"),
    };
    let written: u64 = stats.written.values().sum();
    let dropped: u64 = stats.dropped.values().sum();
    let mb = stats.bytes as f64 / 1e6;
    if let Some(f) = &args.file {
        tracing::info!(
            "recorded {written} messages ({dropped} dropped) in {:.1} s into {}: {mb:.2} MB, {:.1} MB/min",
            stats.seconds,
            f.display(),
            mb / (stats.seconds / 60.0).max(1e-9)
        );
    }
    Ok(stats)
}

/// Run `vigil replay`; the outcome says whether the stack answered as recorded.
pub fn replay(src: &ConfigSource, cfg: &Config, args: &ReplayArgs) -> Result<ReplayOutcome> {
    let rec = read(&args.file)?;
    if let Some(t) = &rec.truncated {
        tracing::warn!(
            "{} ends early ({t}); replaying what it holds",
            args.file.display()
        );
    }
    let tmp = std::env::temp_dir().join(format!("vigil-replay-{}.toml", std::process::id()));
    let config = if args.current_config {
        src.path.clone()
    } else {
        let text = rec
            .metadata
            .get("vigil.run")
            .and_then(|m| m.get("config"))
            .with_context(|| {
                format!(
                    "{} records no configuration; use --current-config",
                    args.file.display()
                )
            })?;
        std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
        tmp.clone()
    };
    let mut b = StackProcess::builder(vigil_client::vigil_exe()).config(&config);
    if args.current_config {
        b = b.overrides(&src.overrides);
    }
    // Lockstep: every stage waits for its input, so the replay does not depend on this
    // machine's speed.
    let (mut stack, client) = b
        .overrides(LOCKSTEP_DEADLINES)
        .prefix(format!(
            "{}_rp{}",
            cfg.ipc.prefix,
            std::process::id() % 100_000
        ))
        .spawn_ready("replay")
        .context("starting the stack for the replay")?;
    let _ = std::fs::remove_file(&tmp);
    let n = rec.of(Topic::Scene).count();
    tracing::info!("replaying {n} scenes of {}", args.file.display());
    let outcome = replay_run(
        &rec,
        &client,
        Duration::from_millis(args.tick_timeout_ms),
        |i, n| {
            if i % 100 == 0 || i == n {
                tracing::info!("{i}/{n} scenes");
            }
        },
    )?;
    stack.stop(Duration::from_secs(10));
    Ok(outcome)
}
