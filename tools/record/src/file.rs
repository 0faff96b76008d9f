//! The MCAP file of a recording: one raw channel per topic of the contract (for replay), the
//! Foxglove views (for people), the run's metadata, written in zstd chunks that are closed at
//! least every flush interval so that a crash loses at most that interval.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};
use thiserror::Error;

use crate::topics::{RAW_ENCODING, Topic};
use crate::viz::View;

/// Errors writing a recording; each names the file.
#[derive(Debug, Error)]
pub enum WriteError {
    #[error("creating the recording {path}: {source}")]
    Create {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("writing the recording {path}: {source}")]
    Write {
        path: PathBuf,
        source: mcap::McapError,
    },
}

impl WriteError {
    /// Whether the disk (or the file system's quota) is full.
    pub fn is_disk_full(&self) -> bool {
        let os = match self {
            WriteError::Create { source, .. } => source.raw_os_error(),
            WriteError::Write {
                source: mcap::McapError::Io(e),
                ..
            } => e.raw_os_error(),
            WriteError::Write { .. } => None,
        };
        matches!(
            os,
            Some(libc::ENOSPC) | Some(libc::EDQUOT) | Some(libc::EFBIG)
        )
    }
}

/// Options of the file.
#[derive(Debug, Clone)]
pub struct FileOptions {
    /// A chunk is closed when it holds this many bytes (before compression).
    pub chunk_bytes: u64,
    /// zstd level.
    pub zstd_level: u32,
}

impl Default for FileOptions {
    fn default() -> Self {
        Self {
            chunk_bytes: 4 << 20,
            zstd_level: 3,
        }
    }
}

/// An open recording.
pub struct McapFile {
    w: mcap::Writer<BufWriter<File>>,
    path: PathBuf,
    raw: [u16; Topic::ALL.len()],
    views: [u16; View::ALL.len()],
    seq: u32,
}

impl McapFile {
    /// Create `path` (replacing it) with every channel declared.
    pub fn create(path: &Path, opts: &FileOptions) -> Result<Self, WriteError> {
        let file = File::create(path).map_err(|source| WriteError::Create {
            path: path.into(),
            source,
        })?;
        let werr = |source| WriteError::Write {
            path: path.into(),
            source,
        };
        let mut w = mcap::WriteOptions::new()
            .profile("")
            .library(format!("vigil {}", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(opts.zstd_level)
            .chunk_size(Some(opts.chunk_bytes))
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(werr)?;
        let none = BTreeMap::new();
        let mut raw = [0; Topic::ALL.len()];
        for (i, t) in Topic::ALL.into_iter().enumerate() {
            let schema = w
                .add_schema(t.type_name(), RAW_ENCODING, t.schema().as_bytes())
                .map_err(werr)?;
            raw[i] = w
                .add_channel(schema, t.channel(), RAW_ENCODING, &none)
                .map_err(werr)?;
        }
        let mut views = [0; View::ALL.len()];
        for (i, v) in View::ALL.into_iter().enumerate() {
            let (name, encoding, data, message_encoding) = v.schema();
            let schema = w.add_schema(&name, &encoding, &data).map_err(werr)?;
            views[i] = w
                .add_channel(schema, v.channel(), &message_encoding, &none)
                .map_err(werr)?;
        }
        Ok(Self {
            w,
            path: path.into(),
            raw,
            views,
            seq: 0,
        })
    }

    fn err(&self, source: mcap::McapError) -> WriteError {
        WriteError::Write {
            path: self.path.clone(),
            source,
        }
    }

    fn write(
        &mut self,
        channel: u16,
        log_ns: u64,
        publish_ns: u64,
        data: &[u8],
    ) -> Result<(), WriteError> {
        self.seq = self.seq.wrapping_add(1);
        let h = MessageHeader {
            channel_id: channel,
            sequence: self.seq,
            log_time: log_ns,
            publish_time: publish_ns,
        };
        self.w
            .write_to_known_channel(&h, data)
            .map_err(|e| self.err(e))
    }

    /// A raw message (prefix, header and payload bytes).
    pub fn raw(
        &mut self,
        t: Topic,
        log_ns: u64,
        publish_ns: u64,
        data: &[u8],
    ) -> Result<(), WriteError> {
        let c = self.raw[t as usize];
        self.write(c, log_ns, publish_ns, data)
    }

    /// A message of a Foxglove view, already encoded.
    pub fn view(&mut self, v: View, log_ns: u64, data: &[u8]) -> Result<(), WriteError> {
        let c = self.views[v as usize];
        self.write(c, log_ns, log_ns, data)
    }

    /// A metadata record.
    pub fn metadata(
        &mut self,
        name: &str,
        values: BTreeMap<String, String>,
    ) -> Result<(), WriteError> {
        self.w
            .write_metadata(&Metadata {
                name: name.into(),
                metadata: values,
            })
            .map_err(|e| self.err(e))
    }

    /// Close the current chunk and hand it to the OS: after this, a `kill -9` loses nothing
    /// written so far.
    pub fn flush(&mut self) -> Result<(), WriteError> {
        self.w.flush().map_err(|e| self.err(e))
    }

    /// Write the summary and footer. Returns the file's size.
    pub fn finish(mut self) -> Result<u64, WriteError> {
        self.w.finish().map_err(|e| self.err(e))?;
        let mut inner = self.w.into_inner();
        use std::io::Write;
        inner.flush().map_err(|e| WriteError::Write {
            path: self.path.clone(),
            source: mcap::McapError::Io(e),
        })?;
        Ok(inner.get_ref().metadata().map(|m| m.len()).unwrap_or(0))
    }
}
