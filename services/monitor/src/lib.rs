//! The CMP safety monitor process.
