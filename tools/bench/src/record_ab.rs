//! `vigil bench --record FILE`: the recorder's cost measured side by side in one run. After the
//! warm-up the run is cut into windows, and a recorder (`vigil record`, the process `vigil run
//! --record` starts) is switched on in every other one; ticks are compared between the windows
//! with and without it. The first second after each switch belongs to neither (the recorder's
//! start-up is paid once in a real run). Starting and stopping happen in a thread of their own,
//! so a switch never delays a release of the source.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Instant;

use serde::Serialize;
use vigil_client::numbered;
use vigil_interfaces::{ActiveTrajectory, Header, Stage, events};
use vigil_record::child::RecorderChild;

use crate::hist::{Latency, Percentiles};

/// Ticks after a switch that count for neither side.
const SETTLE_TICKS: u64 = 10;

/// Which side of the comparison a tick is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    Off,
    On,
}

/// The windows of a run.
#[derive(Debug, Clone, Copy)]
pub struct Windows {
    pub warm_ticks: u64,
    pub window_ticks: u64,
}

impl Windows {
    /// The side of tick `seq`, `None` during warm-up and just after a switch.
    pub fn side(&self, seq: u64) -> Option<Side> {
        let k = seq.checked_sub(self.warm_ticks)?;
        let w = self.window_ticks.max(1);
        if k % w < SETTLE_TICKS {
            return None;
        }
        Some(if (k / w) % 2 == 1 {
            Side::On
        } else {
            Side::Off
        })
    }

    /// At tick `seq`, the recorder must be switched to this (on a window's first tick).
    pub fn switch_at(&self, seq: u64) -> Option<Side> {
        let k = seq.checked_sub(self.warm_ticks)?;
        let w = self.window_ticks.max(1);
        (k % w == 0).then(|| {
            if (k / w) % 2 == 1 {
                Side::On
            } else {
                Side::Off
            }
        })
    }
}

/// One side's figures.
#[derive(Debug, Default, Serialize)]
pub struct SideReport {
    pub ticks: u64,
    pub deadline_misses: u64,
    /// End to end, ticks without a plan request.
    pub tick: Percentiles,
    /// End to end, ticks with one.
    pub replan: Percentiles,
}

/// The comparison (`--json`: `record`).
#[derive(Debug, Serialize)]
pub struct RecordReport {
    pub window_s: f64,
    pub off: SideReport,
    pub on: SideReport,
    /// `on.tick.p99 - off.tick.p99`.
    pub tick_p99_delta_ms: f64,
    pub replan_p99_delta_ms: f64,
    /// Bytes written over the seconds the recorder ran.
    pub recorded_bytes: u64,
    pub recorded_seconds: f64,
    pub mb_per_minute: f64,
    pub files: Vec<PathBuf>,
}

#[derive(Default)]
struct Acc {
    ticks: u64,
    misses: u64,
    tick: Latency,
    replan: Latency,
}

/// The recorder switch and the two sides' figures.
pub struct RecordAb {
    pub windows: Windows,
    window_s: f64,
    tx: Option<mpsc::Sender<Option<PathBuf>>>,
    worker: Option<std::thread::JoinHandle<(u64, f64, Vec<PathBuf>)>>,
    file: PathBuf,
    started: u32,
    off: Acc,
    on: Acc,
}

impl RecordAb {
    /// Record the stack of `config_args` (its prefix among them) into `file`, `file.1`, … .
    pub fn new(
        exe: &Path,
        config_args: Vec<String>,
        file: &Path,
        windows: Windows,
        window_s: f64,
    ) -> Self {
        let (tx, rx) = mpsc::channel::<Option<PathBuf>>();
        let exe = exe.to_path_buf();
        let worker = std::thread::spawn(move || {
            let (mut bytes, mut secs, mut files) = (0u64, 0f64, vec![]);
            let mut current: Option<(RecorderChild, PathBuf, Instant)> = None;
            let mut finish = |c: Option<(RecorderChild, PathBuf, Instant)>| {
                if let Some((child, path, t0)) = c {
                    child.stop();
                    secs += t0.elapsed().as_secs_f64();
                    bytes += std::fs::metadata(&path).map_or(0, |m| m.len());
                    files.push(path);
                }
            };
            for cmd in rx {
                match cmd {
                    Some(path) => match RecorderChild::start(&exe, &config_args, Some(&path), None)
                    {
                        Ok(c) => current = Some((c, path, Instant::now())),
                        Err(e) => eprintln!("vigil bench: the recorder did not start: {e:#}"),
                    },
                    None => finish(current.take()),
                }
            }
            finish(current.take());
            (bytes, secs, files)
        });
        Self {
            windows,
            window_s,
            tx: Some(tx),
            worker: Some(worker),
            file: file.to_path_buf(),
            started: 0,
            off: Acc::default(),
            on: Acc::default(),
        }
    }

    /// Called before tick `seq` is released: switch the recorder when a window starts.
    pub fn before_tick(&mut self, seq: u64) {
        let Some(side) = self.windows.switch_at(seq) else {
            return;
        };
        let cmd = match side {
            Side::On => {
                let path = if self.started == 0 {
                    self.file.clone()
                } else {
                    numbered(&self.file, self.started as usize)
                };
                self.started += 1;
                Some(path)
            }
            Side::Off => None,
        };
        if let Some(tx) = &self.tx {
            let _ = tx.send(cmd);
        }
    }

    /// An answer: its end-to-end latency `e2e_ns`, on the side of its tick.
    pub fn observe(&mut self, h: &Header, a: &ActiveTrajectory, e2e_ns: Option<u64>) {
        let Some(side) = self.windows.side(h.seq) else {
            return;
        };
        let acc = match side {
            Side::Off => &mut self.off,
            Side::On => &mut self.on,
        };
        acc.ticks += 1;
        const MISSES: u32 = events::PLAN_DEADLINE_MISS
            | events::VERDICT_DEADLINE_MISS
            | events::SNAPSHOT_DEADLINE_MISS;
        if a.events & MISSES != 0 {
            acc.misses += 1;
        }
        if let Some(ns) = e2e_ns {
            if h.at(Stage::RequestOut).is_some() {
                acc.replan.record_ns(ns);
            } else {
                acc.tick.record_ns(ns);
            }
        }
    }

    /// Stop the recorder and report.
    pub fn finish(mut self) -> RecordReport {
        drop(self.tx.take());
        let (bytes, secs, files) = self
            .worker
            .take()
            .and_then(|w| w.join().ok())
            .unwrap_or_default();
        let side = |a: &Acc| SideReport {
            ticks: a.ticks,
            deadline_misses: a.misses,
            tick: a.tick.percentiles(),
            replan: a.replan.percentiles(),
        };
        let (off, on) = (side(&self.off), side(&self.on));
        RecordReport {
            window_s: self.window_s,
            tick_p99_delta_ms: on.tick.p99_ms - off.tick.p99_ms,
            replan_p99_delta_ms: on.replan.p99_ms - off.replan.p99_ms,
            off,
            on,
            recorded_bytes: bytes,
            recorded_seconds: secs,
            mb_per_minute: if secs > 0.0 {
                bytes as f64 / 1e6 / (secs / 60.0)
            } else {
                0.0
            },
            files,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_alternate_after_the_warm_up_and_skip_the_settling_ticks() {
        let w = Windows {
            warm_ticks: 30,
            window_ticks: 100,
        };
        assert_eq!(w.side(29), None);
        assert_eq!(w.switch_at(30), Some(Side::Off));
        assert_eq!(w.side(30 + SETTLE_TICKS - 1), None);
        assert_eq!(w.side(30 + SETTLE_TICKS), Some(Side::Off));
        assert_eq!(w.switch_at(130), Some(Side::On));
        assert_eq!(w.side(135), None);
        assert_eq!(w.side(229), Some(Side::On));
        assert_eq!(w.side(245), Some(Side::Off));
        assert_eq!(w.switch_at(131), None);
    }
}
