//! Matrix products on faer, and the counters the benchmark reads.
//!
//! Every large product of the network goes through [`xwt`]: `y = x·Wᵀ`, with `x` a tall
//! row-major activation matrix (rows = agents × modes × neighbours) and `W` a PyTorch
//! `Linear` weight `[out, in]` read in place as the column-major `Wᵀ` — no transposed copy.
//! faer runs single-threaded (`Par::Seq`): one core per process, and a fixed summation order so
//! two runs are bit-identical.
//!
//! The counters (FLOPs issued, distinct shapes) are thread-local plain cells: no atomics on the
//! hot path and no allocation, so they are always on.

#![forbid(unsafe_code)]

use std::cell::RefCell;

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

/// `y[m×n] (+)= x[m×k] · Wᵀ`, `W` being `[n][k]` row-major.
///
/// Strides are in elements between consecutive rows (`ldx ≥ k`, `ldw ≥ k`, `ldy ≥ n`); the slices
/// start at element (0, 0). With `accumulate` the product is added to `y`.
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn xwt(
    y: &mut [f32],
    ldy: usize,
    x: &[f32],
    ldx: usize,
    w: &[f32],
    ldw: usize,
    m: usize,
    k: usize,
    n: usize,
    accumulate: bool,
) {
    if m == 0 || n == 0 {
        return;
    }
    record(m, k, n);
    let x = MatRef::from_row_major_slice_with_stride(x, m, k, ldx);
    let wt = MatRef::from_column_major_slice_with_stride(w, k, n, ldw);
    // Not `MatMut::from_row_major_slice_with_stride_mut`: in faer 0.24.4 it builds a
    // column-major view (row stride 1, column stride `ldy`) after checking row-major bounds, so
    // it writes out of bounds. The transposed column-major view is the row-major matrix.
    let y = MatMut::from_column_major_slice_with_stride_mut(y, n, m, ldy).transpose_mut();
    let acc = if accumulate {
        Accum::Add
    } else {
        Accum::Replace
    };
    matmul(y, acc, x, wt, 1.0f32, Par::Seq);
}

/// Distinct GEMM shapes remembered per thread; more are counted in FLOPs but not listed.
pub const MAX_SHAPES: usize = 96;

/// One GEMM shape `(m, k, n)` and how often it was issued.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Shape {
    pub m: u32,
    pub k: u32,
    pub n: u32,
    pub count: u32,
}

impl Shape {
    /// FLOPs of one product of this shape (a multiply-add counts 2).
    pub fn flops(&self) -> u64 {
        2 * self.m as u64 * self.k as u64 * self.n as u64
    }
}

/// What the GEMMs issued on this thread since the last [`reset_stats`] cost.
#[derive(Debug, Clone, Copy)]
pub struct Stats {
    pub flops: u64,
    /// FLOPs of the attention kernels (not GEMMs): the decoder's fused edge attention and the
    /// backbone's score/softmax/weighted-sum loops, counted per edge by [`record_kernel`].
    pub kernel_flops: u64,
    pub calls: u64,
    pub shapes: [Shape; MAX_SHAPES],
    pub n_shapes: usize,
}

impl Stats {
    const fn new() -> Self {
        Self {
            flops: 0,
            kernel_flops: 0,
            calls: 0,
            shapes: [Shape {
                m: 0,
                k: 0,
                n: 0,
                count: 0,
            }; MAX_SHAPES],
            n_shapes: 0,
        }
    }
    /// The distinct shapes issued.
    pub fn shapes(&self) -> &[Shape] {
        &self.shapes[..self.n_shapes]
    }
}

thread_local! {
    static STATS: RefCell<Stats> = const { RefCell::new(Stats::new()) };
}

#[inline]
fn record(m: usize, k: usize, n: usize) {
    STATS.with(|s| {
        let Ok(mut s) = s.try_borrow_mut() else {
            return;
        };
        s.flops += 2 * (m * k * n) as u64;
        s.calls += 1;
        let (m, k, n) = (m as u32, k as u32, n as u32);
        let used = s.n_shapes;
        if let Some(e) = s.shapes[..used]
            .iter_mut()
            .find(|e| e.m == m && e.k == k && e.n == n)
        {
            e.count += 1;
        } else if used < MAX_SHAPES {
            s.shapes[used] = Shape { m, k, n, count: 1 };
            s.n_shapes += 1;
        }
    });
}

/// Count `flops` of a non-GEMM kernel (see [`Stats::kernel_flops`]).
#[inline]
pub fn record_kernel(flops: u64) {
    STATS.with(|s| {
        if let Ok(mut s) = s.try_borrow_mut() {
            s.kernel_flops += flops;
        }
    });
}

/// Zero this thread's counters.
pub fn reset_stats() {
    STATS.with(|s| *s.borrow_mut() = Stats::new());
}

/// This thread's counters.
pub fn stats() -> Stats {
    STATS.with(|s| *s.borrow())
}

/// Issue one small product so faer's per-thread packing buffer (sized to the L3 cache, allocated on
/// a thread's first large GEMM) exists before the first forward pass: after this, the forward
/// passes of this thread allocate nothing.
pub fn warm_up() {
    let a = [0.0f32; 64 * 64];
    let b = [0.0f32; 64 * 64];
    let mut c = [0.0f32; 64 * 64];
    xwt(&mut c, 64, &a, 64, &b, 64, 64, 64, 64, false);
    let mut s = stats();
    s.flops = s.flops.saturating_sub(2 * 64 * 64 * 64);
    s.calls = s.calls.saturating_sub(1);
    STATS.with(|t| *t.borrow_mut() = s);
}

/// Best time of one GEMM of shape `s` in isolation, hot cache, the forward pass's layout
/// (row-major x and y, W `[n][k]`), in seconds. It allocates its operands: a calibration for
/// benchmarks, not for the tick path.
pub fn gemm_seconds(s: &Shape) -> f64 {
    let (m, k, n) = (s.m as usize, s.k as usize, s.n as usize);
    let x: Vec<f32> = (0..m * k)
        .map(|i| ((i * 7919) % 13) as f32 * 0.1 - 0.6)
        .collect();
    let w: Vec<f32> = (0..n * k)
        .map(|i| ((i * 104729) % 11) as f32 * 0.1 - 0.5)
        .collect();
    let mut y = vec![0.0f32; m * n];
    let reps = (2e7 / (2.0 * (m * k * n) as f64)).clamp(20.0, 20000.0) as usize;
    let mut best = f64::MAX;
    for _ in 0..7 {
        let t = std::time::Instant::now();
        for _ in 0..reps {
            xwt(&mut y, n, &x, k, &w, k, m, k, n, false);
        }
        best = best.min(t.elapsed().as_secs_f64() / reps as f64);
    }
    std::hint::black_box(&y);
    best
}

/// This machine's GEMM peak on one thread, GFLOP/s: the best of a few large square products.
/// Printed beside absolute times, so figures from machines of different SIMD speed can be
/// compared as ratios.
pub fn gemm_peak_gflops() -> f64 {
    [128u32, 256, 384]
        .iter()
        .map(|&n| {
            let s = Shape {
                m: n,
                k: n,
                n,
                count: 1,
            };
            s.flops() as f64 / gemm_seconds(&s) / 1e9
        })
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xwt_matches_hand_computed() {
        // x = [[1, 2], [3, 4], [5, 6]], W = [[1, 0], [0, 1], [1, 1]] (3 outputs, 2 inputs).
        let x = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let w = [1.0, 0.0, 0.0, 1.0, 1.0, 1.0];
        let mut y = [0.0f32; 9];
        xwt(&mut y, 3, &x, 2, &w, 2, 3, 2, 3, false);
        assert_eq!(y, [1.0, 2.0, 3.0, 3.0, 4.0, 7.0, 5.0, 6.0, 11.0]);
        xwt(&mut y, 3, &x, 2, &w, 2, 3, 2, 3, true);
        assert_eq!(y[8], 22.0);
    }

    #[test]
    fn strided_views() {
        // Use columns 1..3 of a 3-wide x and write into columns 1..2 of a 4-wide y.
        let x = [9.0, 1.0, 2.0, 9.0, 3.0, 4.0];
        let w = [1.0, 1.0, 9.0, 2.0, 0.0, 9.0]; // rows [1, 1], [2, 0] with stride 3
        let mut y = [0.0f32; 8];
        xwt(&mut y[1..], 4, &x[1..], 3, &w, 3, 2, 2, 2, false);
        assert_eq!(y, [0.0, 3.0, 2.0, 0.0, 0.0, 7.0, 6.0, 0.0]);
    }

    #[test]
    fn counts_flops_and_shapes() {
        reset_stats();
        let x = [1.0f32; 6];
        let w = [1.0f32; 6];
        let mut y = [0.0f32; 9];
        xwt(&mut y, 3, &x, 2, &w, 2, 3, 2, 3, false);
        xwt(&mut y, 3, &x, 2, &w, 2, 3, 2, 3, false);
        let s = stats();
        assert_eq!(s.flops, 2 * 2 * 3 * 2 * 3);
        assert_eq!(s.calls, 2);
        assert_eq!(
            s.shapes(),
            &[Shape {
                m: 3,
                k: 2,
                n: 3,
                count: 2
            }]
        );
    }
}
