//! # vigil-model
//!
//! The network of the paper, agent-centric throughout (see `MODEL.md` beside this crate for the
//! exact architecture shared with the PyTorch reference in `tools/train`).
//!
//! - [`features`]: `SceneInput` → `ModelInput` (what the network sees);
//! - [`dataset`]: training samples on disk;
//! - [`weights`]: the tensor table, loading and checking `model.safetensors` + `model.json`;
//! - [`linalg`], [`simd`], [`layers`], [`attention`]: the building blocks on faer;
//! - [`backbone`], [`decoder`]: the two halves of the forward pass;
//! - [`model`]: the public entry points [`Model`], [`Workspace`], [`Decoded`].

// Numeric kernels index several parallel arrays by the same loop variable, and the layer
// entry points take (matrix, stride, rows) triples: both lints would make them harder to read.
#![allow(clippy::needless_range_loop, clippy::too_many_arguments)]

pub mod attention;
pub mod backbone;
pub mod dataset;
pub mod decoder;
pub mod features;
pub mod geometry;
pub mod layers;
pub mod linalg;
pub mod model;
pub mod predict;
pub mod prof;
pub mod simd;
pub mod simd16;
pub mod weights;
pub mod workspace;

pub use model::{Decoded, Model, Workspace};
pub use weights::{LoadError, Weights};
