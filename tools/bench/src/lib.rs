//! End-to-end latency measurement.
