//! # vigil-model
//!
//! The network of the paper, agent-centric throughout (see `MODEL.md` beside this crate for the
//! exact architecture shared with the PyTorch reference in `tools/train`).

pub mod dataset;
pub mod features;
