//! Ring mode (`vigil record --ring-seconds S`): the recording is cut into segments of
//! `--segment-seconds`, each a complete MCAP file (`FILE.0.mcap`, `FILE.1.mcap`, …, the run's
//! metadata in each), and segments older than S seconds are deleted — so the disk holds the last
//! S seconds, whatever the length of the run. A fallback or a worker failure freezes the window
//! around it: the segment it falls in, the one before and the one after are renamed
//! `FILE.N.frozen.mcap` and never deleted.

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::file::{FileOptions, McapFile, WriteError};

/// How a ring keeps its segments.
#[derive(Debug, Clone)]
pub struct RingOptions {
    /// Keep segments closed less than this long ago (and the frozen ones).
    pub keep: Duration,
    /// Length of a segment.
    pub segment: Duration,
}

#[derive(Debug)]
struct Segment {
    path: PathBuf,
    closed: Instant,
    frozen: bool,
}

/// The segments of a ring recording.
pub struct Ring {
    opts: RingOptions,
    base: PathBuf,
    file_opts: FileOptions,
    metadata: BTreeMap<String, String>,
    n: usize,
    opened: Instant,
    current_frozen: bool,
    freeze_next: bool,
    closed: VecDeque<Segment>,
    /// Bytes of the segments closed so far (deleted ones included).
    pub bytes: u64,
    /// Segments deleted.
    pub deleted: u64,
}

/// `FILE.N.frozen.mcap` for `FILE.N.mcap`.
pub fn frozen_path(p: &Path) -> PathBuf {
    let stem = p.file_stem().unwrap_or_default().to_os_string();
    let mut name = stem;
    name.push(".frozen");
    if let Some(e) = p.extension() {
        name.push(".");
        name.push(e);
    }
    p.with_file_name(name)
}

impl Ring {
    /// The ring of `base`; returns it with its first segment open.
    pub fn start(
        base: &Path,
        opts: RingOptions,
        file_opts: FileOptions,
        metadata: BTreeMap<String, String>,
    ) -> Result<(Self, McapFile), WriteError> {
        let ring = Self {
            opts,
            base: base.to_path_buf(),
            file_opts,
            metadata,
            n: 0,
            opened: Instant::now(),
            current_frozen: false,
            freeze_next: false,
            closed: VecDeque::new(),
            bytes: 0,
            deleted: 0,
        };
        let f = ring.open()?;
        Ok((ring, f))
    }

    fn path(&self, n: usize) -> PathBuf {
        vigil_client::numbered(&self.base, n)
    }

    fn open(&self) -> Result<McapFile, WriteError> {
        let mut f = McapFile::create(&self.path(self.n), &self.file_opts)?;
        f.metadata("vigil.run", self.metadata.clone())?;
        Ok(f)
    }

    /// Whether the open segment is full.
    pub fn due(&self) -> bool {
        self.opened.elapsed() >= self.opts.segment
    }

    /// Close `file` (the open segment), open the next and delete what fell out of the ring.
    pub fn rotate(&mut self, file: McapFile) -> Result<McapFile, WriteError> {
        self.bytes += file.finish()?;
        let mut seg = Segment {
            path: self.path(self.n),
            closed: Instant::now(),
            frozen: false,
        };
        if self.current_frozen {
            freeze(&mut seg);
        }
        self.closed.push_back(seg);
        self.n += 1;
        self.current_frozen = std::mem::take(&mut self.freeze_next);
        self.opened = Instant::now();
        let next = self.open()?;
        self.prune();
        Ok(next)
    }

    fn prune(&mut self) {
        let keep = self.opts.keep;
        let before = self.closed.len();
        self.closed.retain(|s| {
            if s.frozen || s.closed.elapsed() < keep {
                return true;
            }
            if let Err(e) = std::fs::remove_file(&s.path) {
                tracing::warn!(path = %s.path.display(), "deleting an old segment: {e}");
            }
            false
        });
        self.deleted += (before - self.closed.len()) as u64;
    }

    /// Freeze the window around now: the open segment, the one before, the one after.
    pub fn freeze(&mut self, why: &str) {
        if !self.current_frozen {
            tracing::warn!(
                segment = %self.path(self.n).display(),
                "{why}: the segments around it are kept"
            );
        }
        self.current_frozen = true;
        self.freeze_next = true;
        if let Some(last) = self.closed.back_mut()
            && !last.frozen
        {
            freeze(last);
        }
    }

    /// Close the last segment (`file`): it is kept whatever its age.
    pub fn finish(mut self, file: McapFile) -> Result<u64, WriteError> {
        self.bytes += file.finish()?;
        if self.current_frozen {
            let mut seg = Segment {
                path: self.path(self.n),
                closed: Instant::now(),
                frozen: false,
            };
            freeze(&mut seg);
        }
        Ok(self.bytes)
    }
}

fn freeze(s: &mut Segment) {
    let to = frozen_path(&s.path);
    match std::fs::rename(&s.path, &to) {
        Ok(()) => s.path = to,
        Err(e) => tracing::warn!(path = %s.path.display(), "marking a kept segment: {e}"),
    }
    s.frozen = true;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frozen_segment_is_named_so() {
        assert_eq!(
            frozen_path(Path::new("d/run.3.mcap")),
            PathBuf::from("d/run.3.frozen.mcap")
        );
    }

    #[test]
    fn the_ring_keeps_the_recent_and_the_frozen_segments_and_deletes_the_rest() {
        let dir = std::env::temp_dir().join(format!("vigil_ring_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let base = dir.join("run.mcap");
        let opts = RingOptions {
            keep: Duration::from_millis(120),
            segment: Duration::ZERO,
        };
        let (mut ring, mut f) =
            Ring::start(&base, opts, FileOptions::default(), BTreeMap::new()).unwrap();
        // Segments 0..=9, one every 50 ms; a fallback while 4 is open.
        for n in 0..10 {
            if n == 4 {
                ring.freeze("a fallback");
            }
            std::thread::sleep(Duration::from_millis(50));
            f = ring.rotate(f).unwrap();
        }
        ring.finish(f).unwrap();
        let mut names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        for n in 3..=5 {
            assert!(names.contains(&format!("run.{n}.frozen.mcap")), "{names:?}");
        }
        for n in [0, 1, 2, 6] {
            assert!(
                !names.iter().any(|x| x.starts_with(&format!("run.{n}."))),
                "{names:?}"
            );
        }
        // The newest (closed within 120 ms, and the last) are still there.
        assert!(names.contains(&"run.10.mcap".to_string()), "{names:?}");
        assert!(names.contains(&"run.9.mcap".to_string()), "{names:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
