//! # vigil-interfaces
//!
//! The wire contract of vigil, which every other crate depends on and which depends on no other
//! crate of ours: the fixed-capacity message types that travel through iceoryx2 shared memory,
//! their capacities, the service names, the validation of incoming scenes, and the typed
//! configuration.

pub mod caps;
pub mod config;
pub mod enums;
pub mod ipc;
pub mod messages;
pub mod report;
pub mod scene;
pub mod testing;
pub mod time;
pub mod validate;

pub use caps::*;
pub use enums::*;
pub use messages::*;
pub use validate::{SceneError, SceneValidator, validate_scene};

/// A zeroed value of a message type, built on the heap (messages are too large for the stack of
/// a test thread or a worker's main).
pub fn boxed_zeroed<T: bytemuck::Zeroable>() -> Box<T> {
    bytemuck::allocation::zeroed_box()
}
