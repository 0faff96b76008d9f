//! The recorder process: a subscriber on every topic of one stack's prefix that copies each
//! sample's bytes into a buffer of a pool sized at start, and a writer thread that turns them into
//! MCAP records. The stack never waits for it: publishers overwrite what a slow subscriber has
//! not taken (iceoryx2's safe overflow), and when the writer falls behind and the pool is empty the
//! sample is dropped and counted, not queued. A disk that fills up stops the recording with a
//! clear message; the stack drives on.

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError, sync_channel};
use std::time::{Duration, Instant};

use foxglove::messages::log::Level;
use iceoryx2::prelude::{CallbackProgression, SignalHandlingMode, WaitSetBuilder};
use thiserror::Error;
use vigil_interfaces::ipc::{Ipc, IpcError, Message, Received, Subscriber, publisher_pid};
use vigil_interfaces::*;
use vigil_worker::Shutdown;

use crate::file::{FileOptions, McapFile, WriteError};
use crate::ring::{Ring, RingOptions};
use crate::topics::{RawPrefix, SnapshotSummary, Topic, max_record_size};
use crate::viz::{self, View};

/// Errors of a recording.
#[derive(Debug, Error)]
pub enum RecordError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("the recorder's wait set: {0}")]
    WaitSet(String),
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error(transparent)]
    Live(#[from] crate::live::LiveError),
    #[error("nothing to record into: neither a file nor a live view")]
    NoOutput,
    #[error("the recorder's writer thread panicked")]
    WriterPanicked,
}

/// How to record.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// The MCAP file (none: the live view only).
    pub path: Option<PathBuf>,
    /// Serve the views live on this `(host, port)` (Foxglove WebSocket protocol).
    pub live: Option<(String, u16)>,
    /// Keep only the last part of the run, in segments (`path` names them).
    pub ring: Option<RingOptions>,
    /// Close the current chunk at least this often (what a `kill -9` may lose).
    pub flush_every: Duration,
    /// Buffers of the pool (each holds the largest message, ~66 kB).
    pub buffers: usize,
    pub file: FileOptions,
}

impl RecordOptions {
    pub fn new(path: Option<PathBuf>) -> Self {
        Self {
            path,
            live: None,
            ring: None,
            flush_every: Duration::from_secs(1),
            buffers: 128,
            file: FileOptions::default(),
        }
    }
}

/// What a recording did, per topic.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RecordStats {
    /// Messages written, by MCAP topic.
    pub written: BTreeMap<String, u64>,
    /// Messages dropped because the writer was behind (the pool was empty), by MCAP topic.
    pub dropped: BTreeMap<String, u64>,
    /// Size of the file at the end.
    pub bytes: u64,
    /// Seconds recorded.
    pub seconds: f64,
}

/// A sample's bytes on their way to the writer. `u64` storage keeps every payload aligned for
/// reading it in place.
struct Slot {
    topic: Topic,
    log_ns: u64,
    publish_ns: u64,
    len: usize,
    buf: Vec<u64>,
}

impl Slot {
    fn bytes(&self) -> &[u8] {
        &bytemuck::cast_slice(&self.buf)[..self.len]
    }
    fn header(&self) -> &Header {
        let o = size_of::<RawPrefix>();
        bytemuck::from_bytes(&self.bytes()[o..o + size_of::<Header>()])
    }
    fn payload<T: bytemuck::Pod>(&self) -> &T {
        let o = size_of::<RawPrefix>() + size_of::<Header>();
        bytemuck::from_bytes(&self.bytes()[o..o + size_of::<T>()])
    }
}

/// Wall-clock nanoseconds (MCAP's log time; viewers show it as a date).
pub fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

struct Ports {
    scene: Subscriber<SceneInput>,
    snapshot: Subscriber<SceneSnapshot>,
    request: Subscriber<PlanRequest>,
    plan: Subscriber<Plan>,
    verdict: Subscriber<SafetyVerdict>,
    active: Subscriber<ActiveTrajectory>,
    heartbeat: Subscriber<Heartbeat>,
    fault: Subscriber<FaultCommand>,
}

/// The receiving side: drains the subscribers into slots.
struct Intake {
    free: Receiver<Slot>,
    full: SyncSender<Slot>,
    dropped: [u64; Topic::ALL.len()],
    writer_gone: bool,
    /// Per-tick topics: the last sequence number taken, to count what the subscriber's queue
    /// overwrote (iceoryx2's safe overflow drops the oldest silently).
    last_seq: [Option<u64>; Topic::ALL.len()],
    /// The total of `dropped`, for the writer's status.
    dropped_total: Arc<AtomicU64>,
}

impl Intake {
    /// Copy every pending sample of `sub` into a slot; `summary` turns a payload into what is
    /// recorded of it (the identity except for snapshots).
    fn drain<M: Message, R: bytemuck::Pod>(
        &mut self,
        sub: &Subscriber<M>,
        summary: impl Fn(&M) -> R,
    ) -> Result<(), IpcError> {
        let t = Topic::of::<M>();
        sub.clear_events();
        while let Some(s) = sub.try_receive()? {
            self.take(t, &s, &summary);
        }
        Ok(())
    }

    fn drain_all(&mut self, p: &Ports) -> Result<(), IpcError> {
        self.drain(&p.scene, id)?;
        self.drain(&p.snapshot, SnapshotSummary::of)?;
        self.drain(&p.request, id)?;
        self.drain(&p.plan, id)?;
        self.drain(&p.verdict, id)?;
        self.drain(&p.active, id)?;
        self.drain(&p.heartbeat, id)?;
        self.drain(&p.fault, id)
    }

    fn take<M: Message, R: bytemuck::Pod>(
        &mut self,
        t: Topic,
        s: &Received<M>,
        summary: &impl Fn(&M) -> R,
    ) {
        let Ok(mut slot) = self.free.try_recv() else {
            self.dropped[t as usize] += 1;
            return;
        };
        let prefix = RawPrefix {
            publisher_pid: publisher_pid(s),
            reserved: 0,
        };
        let header = *s.user_header();
        let body = summary(s.payload());
        if matches!(t, Topic::Scene | Topic::Active) {
            // Once per tick: a gap in the tick numbers is a loss in the subscriber's queue (a new
            // episode restarts them, which is not).
            let last = &mut self.last_seq[t as usize];
            if let Some(l) = *last
                && header.seq > l + 1
            {
                self.dropped[t as usize] += header.seq - l - 1;
            }
            *last = Some(header.seq);
        }
        let (a, b, c) = (size_of::<RawPrefix>(), size_of::<Header>(), size_of::<R>());
        let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut slot.buf);
        bytes[..a].copy_from_slice(bytemuck::bytes_of(&prefix));
        bytes[a..a + b].copy_from_slice(bytemuck::bytes_of(&header));
        bytes[a + b..a + b + c].copy_from_slice(bytemuck::bytes_of(&body));
        slot.topic = t;
        slot.len = a + b + c;
        slot.log_ns = wall_ns();
        slot.publish_ns = header.at(Stage::Source).unwrap_or(0);
        match self.full.try_send(slot) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => self.dropped[t as usize] += 1,
            Err(TrySendError::Disconnected(_)) => self.writer_gone = true,
        }
    }
}

fn id<M: Copy>(m: &M) -> M {
    *m
}

/// Record the stack under `ipc` until `shutdown` (or until writing fails). `metadata` is written
/// first (config, model hash…); `ready` is called once every subscriber is connected.
pub fn record(
    ipc: &Ipc,
    metadata: BTreeMap<String, String>,
    opts: &RecordOptions,
    shutdown: &Shutdown,
    ready: impl FnOnce(),
) -> Result<RecordStats, RecordError> {
    let node = ipc.node("recorder")?;
    ipc.create_all(&node)?;
    let ports = Ports {
        scene: ipc.subscriber(&node)?,
        snapshot: ipc.subscriber(&node)?,
        request: ipc.subscriber(&node)?,
        plan: ipc.subscriber(&node)?,
        verdict: ipc.subscriber(&node)?,
        active: ipc.subscriber(&node)?,
        heartbeat: ipc.subscriber(&node)?,
        fault: ipc.subscriber(&node)?,
    };
    if opts.path.is_none() && opts.live.is_none() {
        return Err(RecordError::NoOutput);
    }
    let (ring, first) = match (&opts.path, &opts.ring) {
        (Some(p), Some(r)) => {
            let (ring, f) = Ring::start(p, r.clone(), opts.file.clone(), metadata.clone())?;
            (Some(ring), Some(f))
        }
        (Some(p), None) => (None, Some(McapFile::create(p, &opts.file)?)),
        (None, _) => (None, None),
    };
    let in_ring = ring.is_some();
    let mut file = Out {
        file: first,
        ring,
        live: match &opts.live {
            Some((host, port)) => {
                let l = crate::live::Live::start(host, *port)?;
                tracing::info!("live view on ws://{host}:{}", l.port());
                Some(l)
            }
            None => None,
        },
    };
    if !in_ring {
        // (A ring writes it into each of its segments.)
        file.metadata("vigil.run", metadata)?;
    }
    file.flush()?;

    // The pool: every buffer sized once, for the largest message.
    let words = max_record_size().div_ceil(8);
    let n = opts.buffers.max(2);
    let (free_tx, free_rx) = sync_channel::<Slot>(n);
    let (full_tx, full_rx) = sync_channel::<Slot>(n);
    for _ in 0..n {
        let _ = free_tx.try_send(Slot {
            topic: Topic::Scene,
            log_ns: 0,
            publish_ns: 0,
            len: 0,
            buf: vec![0; words],
        });
    }
    let flush_every = opts.flush_every;
    let started = Instant::now();
    // The intake's loss counts, handed over at the end for the file's last metadata record.
    let (dropped_tx, dropped_rx) = std::sync::mpsc::channel::<[u64; Topic::ALL.len()]>();
    let dropped_total = Arc::new(AtomicU64::new(0));
    let status = Status {
        ipc: ipc.clone(),
        dropped: dropped_total.clone(),
    };
    let writer = std::thread::Builder::new()
        .name("mcap-writer".into())
        .spawn(move || write_loop(file, full_rx, free_tx, dropped_rx, status, flush_every))
        .map_err(|e| RecordError::WaitSet(format!("starting the writer thread: {e}")))?;

    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<iceoryx2::prelude::ipc::Service>()
        .map_err(|e| RecordError::WaitSet(format!("{e:?}")))?;
    let attach = |l| {
        waitset
            .attach_notification(l)
            .map_err(|e| RecordError::WaitSet(format!("{e:?}")))
    };
    let _guards = [
        attach(ports.scene.listener())?,
        attach(ports.snapshot.listener())?,
        attach(ports.request.listener())?,
        attach(ports.plan.listener())?,
        attach(ports.verdict.listener())?,
        attach(ports.active.listener())?,
        attach(ports.heartbeat.listener())?,
        attach(ports.fault.listener())?,
    ];
    let mut intake = Intake {
        free: free_rx,
        full: full_tx,
        dropped: [0; Topic::ALL.len()],
        writer_gone: false,
        last_seq: [None; Topic::ALL.len()],
        dropped_total,
    };
    tracing::info!(path = ?opts.path, prefix = ipc.prefix(), "recording");
    ready();
    let mut last_connect = Instant::now();
    while !shutdown.requested() && !intake.writer_gone {
        // Woken by any topic's notifier; the timeout bounds how late a shutdown is seen.
        let _ = waitset.wait_and_process_once_with_timeout(
            |_| CallbackProgression::Continue,
            Duration::from_millis(100),
        );
        if last_connect.elapsed() > Duration::from_millis(500) {
            // Publishers that appeared since (a restarted worker) are connected here.
            for u in [
                &ports.scene as &dyn Connect,
                &ports.snapshot,
                &ports.request,
                &ports.plan,
                &ports.verdict,
                &ports.active,
                &ports.heartbeat,
                &ports.fault,
            ] {
                u.connect();
            }
            last_connect = Instant::now();
        }
        intake.drain_all(&ports)?;
        intake
            .dropped_total
            .store(intake.dropped.iter().sum(), Ordering::Relaxed);
    }
    // What arrived between the last wake-up and the shutdown request.
    intake.drain_all(&ports)?;
    let dropped = intake.dropped;
    let _ = dropped_tx.send(dropped);
    drop(intake);
    let mut stats = writer.join().map_err(|_| RecordError::WriterPanicked)??;
    for t in Topic::ALL {
        if dropped[t as usize] > 0 {
            stats
                .dropped
                .insert(t.channel().into(), dropped[t as usize]);
        }
    }
    stats.seconds = started.elapsed().as_secs_f64();
    Ok(stats)
}

/// What the writer thread needs to publish its progress.
struct Status {
    ipc: Ipc,
    dropped: Arc<AtomicU64>,
}

trait Connect {
    fn connect(&self);
}
impl<M: Message> Connect for Subscriber<M> {
    fn connect(&self) {
        self.update_connections();
    }
}

/// The writer thread: raw records, the Foxglove views, a flush at least every `flush_every`,
/// and on the end of the intake the summary.
fn write_loop(
    mut file: Out,
    full: Receiver<Slot>,
    free: SyncSender<Slot>,
    dropped: Receiver<[u64; Topic::ALL.len()]>,
    status: Status,
    flush_every: Duration,
) -> Result<RecordStats, RecordError> {
    // What has been written, published from here (ports are per thread): a recording lockstep
    // source waits for its tick to be written, so the pool never runs dry however fast it goes.
    let node = status.ipc.node("recorder_writer")?;
    let publisher = status.ipc.publisher::<RecorderStatus>(&node)?;
    let mut st = RecorderStatus {
        last_active_tick: u64::MAX,
        ..Default::default()
    };
    let mut written = [0u64; Topic::ALL.len()];
    let mut pids: BTreeMap<&'static str, BTreeSet<u32>> = BTreeMap::new();
    let mut out = Vec::with_capacity(1 << 16);
    let mut last_flush = Instant::now();
    let mut last_events = 0u32;
    let mut last_lanes = None;
    loop {
        let wait = flush_every.saturating_sub(last_flush.elapsed());
        match full.recv_timeout(wait) {
            Ok(slot) => {
                file.rotate_if_due()?;
                write_one(
                    &mut file,
                    &slot,
                    &mut out,
                    &mut pids,
                    &mut last_events,
                    &mut last_lanes,
                )?;
                written[slot.topic as usize] += 1;
                match slot.topic {
                    Topic::Scene => st.scenes += 1,
                    Topic::Active => {
                        st.last_active_tick = slot.header().seq;
                        st.dropped = status.dropped.load(Ordering::Relaxed);
                        publisher.update_connections();
                        publisher.publish_copy(&Header::default(), &st)?;
                    }
                    _ => {}
                }
                let _ = free.try_send(slot);
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        if last_flush.elapsed() >= flush_every {
            file.flush()?;
            last_flush = Instant::now();
        }
    }
    let mut stats = RecordStats::default();
    for t in Topic::ALL {
        stats
            .written
            .insert(t.channel().into(), written[t as usize]);
    }
    let procs = pids
        .into_iter()
        .map(|(k, v)| {
            let list: Vec<String> = v.iter().map(u32::to_string).collect();
            (k.to_string(), list.join(","))
        })
        .collect();
    file.metadata("vigil.processes", procs)?;
    let mut counts: BTreeMap<String, String> = stats
        .written
        .iter()
        .map(|(k, v)| (format!("written {k}"), v.to_string()))
        .collect();
    if let Ok(d) = dropped.try_recv() {
        for t in Topic::ALL {
            counts.insert(
                format!("dropped {}", t.channel()),
                d[t as usize].to_string(),
            );
        }
    }
    file.metadata("vigil.recorder", counts)?;
    stats.bytes = file.finish()?;
    Ok(stats)
}

/// Names of the danger bits of a verdict.
fn danger_names(flags: u8) -> Vec<&'static str> {
    [
        (danger::COLLISION, "collision"),
        (danger::TTC, "ttc"),
        (danger::OFFROAD, "offroad"),
        (danger::SHORT, "plan too short"),
        (danger::OBSTACLE, "obstacle"),
    ]
    .into_iter()
    .filter(|(b, _)| flags & b != 0)
    .map(|(_, n)| n)
    .collect()
}

/// Where the writer thread's records go: the file, the live view, or both.
struct Out {
    file: Option<McapFile>,
    ring: Option<Ring>,
    live: Option<crate::live::Live>,
}

impl Out {
    /// In ring mode, start the next segment when the open one is full.
    fn rotate_if_due(&mut self) -> Result<(), WriteError> {
        if let (Some(r), Some(_)) = (&mut self.ring, &self.file)
            && r.due()
        {
            let f = self.file.take().expect("checked above");
            self.file = Some(r.rotate(f)?);
        }
        Ok(())
    }

    /// A fallback or a failure: in ring mode, keep the segments around it.
    fn freeze(&mut self, why: &str) {
        if let Some(r) = &mut self.ring {
            r.freeze(why);
        }
    }

    fn raw(
        &mut self,
        t: Topic,
        log_ns: u64,
        publish_ns: u64,
        data: &[u8],
    ) -> Result<(), WriteError> {
        match &mut self.file {
            Some(f) => f.raw(t, log_ns, publish_ns, data),
            None => Ok(()),
        }
    }

    fn view(&mut self, v: View, log_ns: u64, data: &[u8]) -> Result<(), WriteError> {
        if let Some(l) = &self.live {
            l.view(v, log_ns, data);
        }
        match &mut self.file {
            Some(f) => f.view(v, log_ns, data),
            None => Ok(()),
        }
    }

    /// Whether a view built now goes anywhere (a live view with no client takes none).
    fn wants_views(&self) -> bool {
        self.file.is_some() || self.live.as_ref().is_some_and(|l| l.has_clients())
    }

    fn metadata(&mut self, name: &str, values: BTreeMap<String, String>) -> Result<(), WriteError> {
        match &mut self.file {
            Some(f) => f.metadata(name, values),
            None => Ok(()),
        }
    }

    fn flush(&mut self) -> Result<(), WriteError> {
        match &mut self.file {
            Some(f) => f.flush(),
            None => Ok(()),
        }
    }

    fn finish(self) -> Result<u64, WriteError> {
        match (self.file, self.ring) {
            (Some(f), Some(r)) => r.finish(f),
            (Some(f), None) => f.finish(),
            (None, _) => Ok(0),
        }
    }
}

/// A hash of the scene's lane points: the lanes are drawn again only when it changes.
fn lanes_hash(s: &SceneInput) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    bytemuck::cast_slice::<LanePoint, u8>(s.lane_points()).hash(&mut h);
    h.finish()
}

fn write_one(
    file: &mut Out,
    slot: &Slot,
    out: &mut Vec<u8>,
    pids: &mut BTreeMap<&'static str, BTreeSet<u32>>,
    last_events: &mut u32,
    last_lanes: &mut Option<(u64, i64, u32)>,
) -> Result<(), WriteError> {
    let ns = slot.log_ns;
    file.raw(slot.topic, ns, slot.publish_ns, slot.bytes())?;
    if !file.wants_views() {
        return Ok(());
    }
    match slot.topic {
        Topic::Scene => {
            let scene = slot.payload::<SceneInput>();
            // The lanes around the ego change with every metre it drives, but a second-old
            // drawing still covers where it is: at most once a second, at once on a new
            // episode.
            let lanes = lanes_hash(scene);
            let t = slot.header().scene_time_ns;
            let due = match *last_lanes {
                None => true,
                Some((h, at, ep)) => {
                    ep != scene.episode || (h != lanes && t.abs_diff(at) >= 1_000_000_000)
                }
            };
            if due {
                viz::lanes(scene, ns, out);
                file.view(View::Lanes, ns, out)?;
                *last_lanes = Some((lanes, t, scene.episode));
            }
            viz::scene(scene, ns, out);
            file.view(View::Scene, ns, out)?;
        }
        Topic::Active => {
            let a = slot.payload::<ActiveTrajectory>();
            viz::active(a, ns, out);
            file.view(View::Active, ns, out)?;
            viz::tick(a, slot.header(), out);
            file.view(View::Tick, ns, out)?;
            const FAILURE: u32 = events::FALLBACK | events::WORKER_FAILED | events::WORKER_GIVEN_UP;
            if a.events & FAILURE != 0 {
                file.freeze(&format!(
                    "tick {}: {}",
                    a.tick,
                    viz::event_names(a.events & FAILURE).join(", ")
                ));
            }
            // Events worth a line: everything but the routine replan bit, once per change.
            let ev = a.events & !events::REPLANNED;
            if ev != 0 && ev != *last_events {
                let level = if ev
                    & (events::FALLBACK | events::WORKER_FAILED | events::WORKER_GIVEN_UP)
                    != 0
                {
                    Level::Error
                } else {
                    Level::Warning
                };
                let msg = format!("tick {}: {}", a.tick, viz::event_names(ev).join(", "));
                viz::log_line(level, "supervisor", msg, ns, out);
                file.view(View::Log, ns, out)?;
            }
            *last_events = ev;
        }
        Topic::Plan => {
            viz::candidates(slot.payload::<Plan>(), ns, out);
            file.view(View::Candidates, ns, out)?;
        }
        Topic::Verdict => {
            let v = slot.payload::<SafetyVerdict>();
            viz::predictions(v, ns, out);
            file.view(View::Predictions, ns, out)?;
            if v.status == VerdictStatus::Danger as u8 {
                let ttc = if v.min_ttc < 1e6 {
                    format!("min TTC {:.2} s, agent {}", v.min_ttc, v.conflict_agent)
                } else {
                    "no TTC conflict".into()
                };
                let msg = format!(
                    "snapshot {}: danger ({}; {ttc})",
                    v.snapshot_seq,
                    danger_names(v.flags).join(", ")
                );
                viz::log_line(Level::Warning, "monitor", msg, ns, out);
                file.view(View::Log, ns, out)?;
            }
        }
        Topic::Heartbeat => {
            let h = slot.payload::<Heartbeat>();
            let kind = WorkerKind::try_from(h.worker).map_or("unknown", |k| k.name());
            let pid = bytemuck::from_bytes::<RawPrefix>(&slot.bytes()[..size_of::<RawPrefix>()])
                .publisher_pid;
            pids.entry(kind).or_default().insert(pid);
        }
        _ => {}
    }
    Ok(())
}
