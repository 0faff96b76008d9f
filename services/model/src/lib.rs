//! # vigil-model
//!
//! The network of the paper, agent-centric throughout (see `MODEL.md` beside this crate for the
//! exact architecture shared with the PyTorch reference in `tools/train`).
//!
//! - [`features`]: `SceneInput` → `ModelInput` (what the network sees);
//! - [`dataset`]: training samples on disk;
//! - [`weights`]: the tensor table, loading and checking `model.safetensors` + `model.json`;
//! - [`linalg`] (faer GEMMs), [`simd`] / [`simd16`] (element-wise kernels), [`layers`],
//!   [`attention`]: the building blocks;
//! - [`backbone`], [`decoder`]: the two halves of the forward pass; [`geometry`]: frames;
//! - [`model`]: the public entry points [`Model`], [`Workspace`], [`Decoded`]; [`predict`]:
//!   reading a [`Decoded`] in the scene frame.
//!
//! ```no_run
//! # use vigil_interfaces::*;
//! # fn demo(input: &ModelInput, plan: &[[f32; 2]; HORIZON]) -> Result<(), vigil_model::LoadError> {
//! use vigil_model::{Decoded, Model, Workspace};
//! let model = Model::load(std::path::Path::new("config/model"))?; // checked against caps
//! let mut ws = Workspace::new(&model); // every buffer, once, on the thread that runs the model
//! let mut features = Box::new([0.0f32; SNAPSHOT_FEATURES]);
//! let mut out = Decoded::boxed();
//! model.backbone(input, &mut ws, &mut features); // encoder, once per tick
//! model.decode_mpp(input, &features, &mut ws, &mut out); // planner: ego + SVs jointly
//! model.decode_cmp(input, &features, plan, &mut ws, &mut out); // monitor: SVs given the plan
//! let k = out.best_mode(1);
//! let xy = out.scene_point(input, 1, k, HORIZON - 1); // R_i·loc + p_i + origin
//! # let _ = xy; Ok(()) }
//! ```
//!
//! The forward calls allocate nothing and are bit-for-bit deterministic (single-threaded faer,
//! fixed summation orders). `model.json` decides the version: v1 decodes every SV for 8 s, v2
//! (`sv_chunks` 6, `decode` = ego_neighbours) only the ego's ≤ 8 neighbours for 3 s, the rest at
//! constant velocity; v3 the ego's neighbours for 8 s with the SV confidence also trained at the
//! monitor's 3 s (`monitor_chunks`, read by `decode_cmp_chunks`); see `MODEL.md` "v2", "v3".
//! `benches/model.rs` prints the FLOPs of the three side by side. The model also says which
//! feature rules it was trained on ([`Model::features`], `features::Rules`): featurise with them.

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
