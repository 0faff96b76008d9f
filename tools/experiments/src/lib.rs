//! # vigil-experiments
//!
//! What is run on the simulated world and reported: `vigil sim` (a scenario suite driven by a
//! planner, scored with nuPlan's metric) and `vigil dataset` ([`cli`]), the paper's ablations
//! ([`ablation`]), per-scenario reports and their text and HTML forms ([`report`], [`html`]),
//! top-down plots ([`plot`]), and the real service stack as the simulator's planner, driven in
//! lockstep over the wire ([`stack`]).

// Loops over several parallel arrays read clearer indexed.
#![allow(clippy::needless_range_loop)]
#![forbid(unsafe_code)]

pub mod ablation;
pub mod cli;
pub mod html;
pub mod plot;
pub mod report;
pub mod stack;
