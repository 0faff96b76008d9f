//! # vigil-record
//!
//! The black box of a stack. `vigil record` subscribes to every topic of a running stack's
//! prefix and writes each sample to an MCAP file twice over: its wire bytes on a raw channel per
//! topic (for `vigil replay`, bit for bit), and what a person looks at in Foxglove's well-known
//! schemas (the scene and the trajectories as `foxglove.SceneUpdate`, events and dangerous
//! verdicts as `foxglove.Log`, a JSON tick record for plots). The run's config, model hash and
//! process ids go into metadata records.
//!
//! The recorder is a process of its own and only subscribes: it cannot slow a tick down, and
//! its death or a full disk costs the recording, not the drive.

pub mod child;
pub mod cli;
pub mod file;
pub mod live;
pub mod read;
pub mod recorder;
pub mod replay;
pub mod ring;
pub mod topics;
pub mod viz;
