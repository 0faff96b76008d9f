//! Closed-loop simulator, scenarios, expert, metrics, dataset export, plots.

pub mod cli;
