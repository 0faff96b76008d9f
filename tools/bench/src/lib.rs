//! # vigil-bench
//!
//! `vigil bench`: the latency a vehicle team would measure. A scene source publishes
//! `SceneInput` at 10 Hz in real time (not lockstep) to a real stack pinned to the given cores;
//! every `ActiveTrajectory` carries the wall-clock stamps of each stage it passed, from which
//! per-stage and end-to-end latencies are read, separately for ticks with and without a plan request (adopted or not).
//! The transport is measured alone as well — one iceoryx2 hop of a `SceneSnapshot`-sized sample
//! next to the same bytes over a Unix domain socket, in the same run — and the network's own
//! CPU time per pass with the machine's GEMM peak, so that the latencies read as ratios.

pub mod cli;
pub mod hist;
pub mod model_cpu;
pub mod plot;
pub mod procstat;
pub mod record_ab;
pub mod source;
pub mod transport;
