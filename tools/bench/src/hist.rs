//! Latency histograms (HDR, microsecond resolution) and their percentiles.

use hdrhistogram::Histogram;
use serde::Serialize;

/// A latency distribution in microseconds.
pub struct Latency {
    h: Histogram<u64>,
}

impl Default for Latency {
    fn default() -> Self {
        // 1 µs … 100 s at 3 significant digits.
        Self {
            h: Histogram::new_with_bounds(1, 100_000_000, 3).expect("valid bounds"),
        }
    }
}

/// Percentiles of a distribution, milliseconds.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Percentiles {
    pub count: u64,
    pub p50_ms: f64,
    pub p90_ms: f64,
    pub p99_ms: f64,
    pub p999_ms: f64,
    pub max_ms: f64,
    pub mean_ms: f64,
}

impl Latency {
    /// Record `ns` nanoseconds.
    pub fn record_ns(&mut self, ns: u64) {
        let _ = self.h.record((ns / 1_000).clamp(1, 100_000_000));
    }
    /// Number of samples.
    pub fn len(&self) -> u64 {
        self.h.len()
    }
    /// Whether empty.
    pub fn is_empty(&self) -> bool {
        self.h.is_empty()
    }
    /// The percentiles.
    pub fn percentiles(&self) -> Percentiles {
        if self.h.is_empty() {
            return Percentiles::default();
        }
        let q = |p: f64| self.h.value_at_quantile(p) as f64 / 1_000.0;
        Percentiles {
            count: self.h.len(),
            p50_ms: q(0.50),
            p90_ms: q(0.90),
            p99_ms: q(0.99),
            p999_ms: q(0.999),
            max_ms: self.h.max() as f64 / 1_000.0,
            mean_ms: self.h.mean() / 1_000.0,
        }
    }
    /// `(value_ms, cumulative fraction)` points for a CDF plot.
    pub fn cdf(&self) -> Vec<(f64, f64)> {
        let n = self.h.len() as f64;
        let mut acc = 0u64;
        let mut out = Vec::new();
        for v in self.h.iter_recorded() {
            acc += v.count_since_last_iteration();
            out.push((v.value_iterated_to() as f64 / 1_000.0, acc as f64 / n));
        }
        out
    }
}
