//! Reading a recording back: every raw message with its prefix and header, the metadata, and
//! where the file ends early (a recorder killed mid-chunk leaves a file readable up to its last
//! complete chunk; what follows is reported, not an error).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mcap::records::Record;
use thiserror::Error;
use vigil_interfaces::Header;

use crate::topics::{RAW_ENCODING, RawPrefix, Topic};

/// Errors reading a recording.
#[derive(Debug, Error)]
pub enum ReadError {
    #[error("reading the recording {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} is not an MCAP file: {source}")]
    NotMcap {
        path: PathBuf,
        source: mcap::McapError,
    },
    #[error(
        "{path}: channel {topic} was written with another layout (its schema says {found:?}, this build expects {expected:?})"
    )]
    Layout {
        path: PathBuf,
        topic: String,
        found: String,
        expected: String,
    },
    #[error("{path}: a {topic} message has {len} bytes, its layout has {expected}")]
    Size {
        path: PathBuf,
        topic: String,
        len: usize,
        expected: usize,
    },
}

/// One raw message.
#[derive(Debug, Clone)]
pub struct RawMessage {
    pub topic: Topic,
    pub log_ns: u64,
    pub publisher_pid: u32,
    pub header: Header,
    /// The payload bytes (the contract's layout; [`RawMessage::get`] reads them).
    pub payload: Vec<u8>,
}

impl RawMessage {
    /// The payload as `T` (copied out: the bytes need not be aligned).
    pub fn get<T: bytemuck::Pod>(&self) -> T {
        bytemuck::pod_read_unaligned(&self.payload[..size_of::<T>()])
    }
}

/// A recording, read.
#[derive(Debug, Default)]
pub struct Recording {
    /// Raw messages, in file order.
    pub messages: Vec<RawMessage>,
    /// Messages of the other channels (the Foxglove views), by topic.
    pub view_counts: BTreeMap<String, u64>,
    /// Schema names of every channel, by topic (e.g. `/scene` → `foxglove.SceneUpdate`).
    pub schemas: BTreeMap<String, String>,
    /// Metadata records, by name.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Why reading stopped before the file's end, for a file cut off by a crash.
    pub truncated: Option<String>,
}

impl Recording {
    /// Raw messages of one topic.
    pub fn of(&self, t: Topic) -> impl Iterator<Item = &RawMessage> {
        self.messages.iter().filter(move |m| m.topic == t)
    }
}

/// Read `path`.
pub fn read(path: &Path) -> Result<Recording, ReadError> {
    let bytes = std::fs::read(path).map_err(|source| ReadError::Io {
        path: path.into(),
        source,
    })?;
    let mut rec = Recording::default();
    let records = mcap::read::ChunkFlattener::new(&bytes).map_err(|source| ReadError::NotMcap {
        path: path.into(),
        source,
    })?;
    // Channel id → its raw topic (None for a view channel), and schema id → (name, data).
    let mut schemas: BTreeMap<u16, (String, String, Vec<u8>)> = BTreeMap::new();
    let mut channels: BTreeMap<u16, (String, Option<Topic>)> = BTreeMap::new();
    let (pre, hdr) = (size_of::<RawPrefix>(), size_of::<Header>());
    let mut seen_any = false;
    for r in records {
        let r = match r {
            Ok(r) => r,
            Err(e) if seen_any => {
                rec.truncated = Some(e.to_string());
                break;
            }
            Err(source) => {
                return Err(ReadError::NotMcap {
                    path: path.into(),
                    source,
                });
            }
        };
        seen_any = true;
        match r {
            Record::Schema { header, data } => {
                schemas.insert(header.id, (header.name, header.encoding, data.into_owned()));
            }
            Record::Channel(c) => {
                let (name, encoding, data) = schemas.get(&c.schema_id).cloned().unwrap_or_default();
                rec.schemas.insert(c.topic.clone(), name.clone());
                let topic = if encoding == RAW_ENCODING {
                    let t = Topic::from_type_name(&name).filter(|t| t.channel() == c.topic);
                    let expected = t.map(Topic::schema).unwrap_or_default();
                    let found = String::from_utf8_lossy(&data).into_owned();
                    if t.is_none() || found != expected {
                        return Err(ReadError::Layout {
                            path: path.into(),
                            topic: c.topic,
                            found,
                            expected,
                        });
                    }
                    t
                } else {
                    None
                };
                channels.insert(c.id, (c.topic, topic));
            }
            Record::Message { header, data } => {
                let Some((name, topic)) = channels.get(&header.channel_id) else {
                    continue;
                };
                let Some(t) = *topic else {
                    *rec.view_counts.entry(name.clone()).or_default() += 1;
                    continue;
                };
                if data.len() != t.record_size() {
                    return Err(ReadError::Size {
                        path: path.into(),
                        topic: name.clone(),
                        len: data.len(),
                        expected: t.record_size(),
                    });
                }
                let prefix: RawPrefix = bytemuck::pod_read_unaligned(&data[..pre]);
                rec.messages.push(RawMessage {
                    topic: t,
                    log_ns: header.log_time,
                    publisher_pid: prefix.publisher_pid,
                    header: bytemuck::pod_read_unaligned(&data[pre..pre + hdr]),
                    payload: data[pre + hdr..].to_vec(),
                });
            }
            Record::Metadata(m) => {
                rec.metadata.insert(m.name, m.metadata);
            }
            _ => {}
        }
    }
    Ok(rec)
}
