//! The transport alone: one hop of a `SceneSnapshot`-sized sample from this process to a peer
//! process, over iceoryx2 (zero copy: the receiver reads the sample where the sender wrote it)
//! and over a Unix domain socket (the same bytes copied through the kernel), measured one way
//! with the shared `CLOCK_MONOTONIC` in the same run.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::process::{Command, Stdio};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use serde::Serialize;
use vigil_interfaces::ipc::Ipc;
use vigil_interfaces::time::now_ns;
use vigil_interfaces::*;

use crate::hist::{Latency, Percentiles};

/// Bytes per sample: a whole `SceneSnapshot`.
pub const SAMPLE_BYTES: usize = core::mem::size_of::<SceneSnapshot>();

/// Result of both transports.
#[derive(Debug, Clone, Serialize)]
pub struct TransportReport {
    pub bytes: usize,
    pub iceoryx2_us: PercentilesUs,
    pub uds_us: PercentilesUs,
}

/// Percentiles in microseconds (the hop is µs-scale).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct PercentilesUs {
    pub count: u64,
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

impl From<Percentiles> for PercentilesUs {
    fn from(p: Percentiles) -> Self {
        Self {
            count: p.count,
            p50: p.p50_ms * 1e3,
            p90: p.p90_ms * 1e3,
            p99: p.p99_ms * 1e3,
            p999: p.p999_ms * 1e3,
            max: p.max_ms * 1e3,
        }
    }
}

fn spawn_peer(
    exe: &std::path::Path,
    mode: &str,
    endpoint: &str,
    count: usize,
) -> Result<std::process::Child> {
    Command::new(exe)
        .args([
            "bench",
            "--transport-peer",
            mode,
            "--endpoint",
            endpoint,
            "--count",
            &count.to_string(),
        ])
        .stdout(Stdio::piped())
        .stdin(Stdio::null())
        .spawn()
        .context("starting the transport peer")
}

fn read_line(
    child: &mut std::process::Child,
) -> Result<(BufReader<std::process::ChildStdout>, String)> {
    let out = child.stdout.take().context("peer stdout")?;
    let mut r = BufReader::new(out);
    let mut line = String::new();
    r.read_line(&mut line)?;
    Ok((r, line))
}

fn finish(
    child: &mut std::process::Child,
    mut r: BufReader<std::process::ChildStdout>,
) -> Result<Percentiles> {
    let mut text = String::new();
    r.read_to_string(&mut text)?;
    let status = child.wait()?;
    if !status.success() {
        bail!("transport peer failed: {status}");
    }
    let p: PercentilesWire =
        serde_json::from_str(text.trim()).with_context(|| format!("peer output {text:?}"))?;
    Ok(p.into())
}

#[derive(serde::Deserialize, Serialize)]
struct PercentilesWire {
    count: u64,
    p50_ms: f64,
    p90_ms: f64,
    p99_ms: f64,
    p999_ms: f64,
    max_ms: f64,
    mean_ms: f64,
}

impl From<PercentilesWire> for Percentiles {
    fn from(w: PercentilesWire) -> Self {
        Percentiles {
            count: w.count,
            p50_ms: w.p50_ms,
            p90_ms: w.p90_ms,
            p99_ms: w.p99_ms,
            p999_ms: w.p999_ms,
            max_ms: w.max_ms,
            mean_ms: w.mean_ms,
        }
    }
}

/// Measure both transports with `count` samples each, one every `interval`.
pub fn measure(exe: &std::path::Path, count: usize, interval: Duration) -> Result<TransportReport> {
    // iceoryx2.
    let prefix = format!("bench_tp_{}", std::process::id());
    let ipc = Ipc::new(&prefix)?;
    let node = ipc.node("bench_tp")?;
    ipc.create_all(&node)?;
    let publisher = ipc.publisher::<SceneSnapshot>(&node)?;
    let mut peer = spawn_peer(exe, "iox", &prefix, count)?;
    let (r, line) = read_line(&mut peer)?;
    if line.trim() != "ready" {
        bail!("transport peer did not get ready: {line:?}");
    }
    publisher.update_connections();
    for k in 0..count + 10 {
        // Stamped where the hand-over starts, as the socket's is before its `write_all`: the
        // loan (which zero-fills the sample, as the stack's publishers do), the payload written
        // in place (as the encoder does), the send and the notification are all in the hop.
        let mut h = Header::new(k as u64, 0);
        h.stamp(Stage::Source);
        let mut s = publisher.loan(&h)?;
        s.payload_mut().backbone_us = k as u32;
        publisher.send(s)?;
        std::thread::sleep(interval);
    }
    let iox = finish(&mut peer, r)?;
    drop(publisher);
    drop(node);

    // Unix domain socket with the same bytes.
    let path = std::env::temp_dir().join(format!("vigil_bench_{}.sock", std::process::id()));
    let _ = std::fs::remove_file(&path);
    let listener = UnixListener::bind(&path).context("binding the benchmark socket")?;
    let mut peer = spawn_peer(exe, "uds", &path.display().to_string(), count)?;
    let (mut stream, _) = listener.accept()?;
    let (r, line) = read_line(&mut peer)?;
    if line.trim() != "ready" {
        bail!("transport peer did not get ready: {line:?}");
    }
    let mut buf: Box<SceneSnapshot> = boxed_zeroed();
    for k in 0..count + 10 {
        buf.backbone_us = k as u32;
        let bytes = bytemuck::bytes_of_mut(&mut *buf);
        bytes[..8].copy_from_slice(&now_ns().to_ne_bytes());
        stream.write_all(bytes)?;
        std::thread::sleep(interval);
    }
    let uds = finish(&mut peer, r)?;
    let _ = std::fs::remove_file(&path);
    Ok(TransportReport {
        bytes: SAMPLE_BYTES,
        iceoryx2_us: iox.into(),
        uds_us: uds.into(),
    })
}

/// The peer side (`vigil bench --transport-peer iox|uds`): receive `count` samples (after 10 of
/// warm-up), print "ready" first and the percentiles as JSON last.
pub fn peer(mode: &str, endpoint: &str, count: usize) -> Result<()> {
    let mut lat = Latency::default();
    let mut out = std::io::stdout();
    match mode {
        "iox" => {
            let ipc = Ipc::new(endpoint)?;
            let node = ipc.node("bench_tp_peer")?;
            let sub = ipc.subscriber::<SceneSnapshot>(&node)?;
            writeln!(out, "ready")?;
            out.flush()?;
            // A subscriber that falls behind loses the oldest samples (safe overflow): stop at
            // the last index rather than after a count.
            let last = (count + 9) as u32;
            let mut first = true;
            loop {
                let wait = if first {
                    Duration::from_secs(10)
                } else {
                    Duration::from_secs(2)
                };
                let Some(s) = sub.receive_timeout(wait)? else {
                    if first {
                        bail!("no sample within 10 s");
                    }
                    break;
                };
                first = false;
                let t = now_ns();
                // Read the payload in place (what a consumer does).
                let k = s.payload().backbone_us;
                if k >= 10 {
                    lat.record_ns(t.saturating_sub(s.user_header().stamps[Stage::Source as usize]));
                }
                if k >= last {
                    break;
                }
            }
        }
        "uds" => {
            let mut stream =
                UnixStream::connect(endpoint).context("connecting to the benchmark socket")?;
            writeln!(out, "ready")?;
            out.flush()?;
            let mut buf: Box<SceneSnapshot> = boxed_zeroed();
            for _ in 0..count + 10 {
                let bytes = bytemuck::bytes_of_mut(&mut *buf);
                stream.read_exact(bytes)?;
                let t = now_ns();
                let sent = u64::from_ne_bytes(bytes[..8].try_into().expect("8 bytes"));
                if buf.backbone_us >= 10 {
                    lat.record_ns(t.saturating_sub(sent));
                }
            }
        }
        other => bail!("unknown transport {other:?} (iox | uds)"),
    }
    let p = lat.percentiles();
    let w = PercentilesWire {
        count: p.count,
        p50_ms: p.p50_ms,
        p90_ms: p.p90_ms,
        p99_ms: p.p99_ms,
        p999_ms: p.p999_ms,
        max_ms: p.max_ms,
        mean_ms: p.mean_ms,
    };
    writeln!(out, "{}", serde_json::to_string(&w)?)?;
    Ok(())
}
