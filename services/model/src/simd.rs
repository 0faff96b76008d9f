//! Element-wise kernels written so LLVM vectorises them, run under AVX2/FMA when the CPU has it.
//!
//! The workspace builds for baseline x86-64, so plain loops would get SSE2 only. [`vectorize`]
//! runs a closure inside pulp's runtime-dispatched `#[target_feature]` context; every helper
//! here is `#[inline(always)]` so it is compiled into that context.
//!
//! Determinism and parity: no helper relies on FMA contraction or on reassociation. Reductions
//! use [`LANES`] explicit partial sums combined in a fixed order, so the scalar fallback and the
//! AVX2 path produce the same bits.

/// Width of the explicit partial sums of every reduction.
pub const LANES: usize = 16;

/// Run `f` with the best instruction set of this CPU enabled for everything inlined into it.
#[inline(always)]
pub fn vectorize<R>(f: impl FnOnce() -> R) -> R {
    pulp::Arch::new().dispatch(f)
}

/// Sum of the lanes in a fixed tree order.
#[inline(always)]
pub fn hsum(a: [f32; LANES]) -> f32 {
    let mut b = [0.0f32; 8];
    for l in 0..8 {
        b[l] = a[l] + a[l + 8];
    }
    let c = [b[0] + b[4], b[1] + b[5], b[2] + b[6], b[3] + b[7]];
    (c[0] + c[2]) + (c[1] + c[3])
}

/// `Σ a[i]·b[i]`; `a.len()` must be a multiple of [`LANES`] (callers use `HIDDEN`-wide rows).
#[inline(always)]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    for (ca, cb) in a.chunks_exact(LANES).zip(b.chunks_exact(LANES)) {
        for l in 0..LANES {
            acc[l] += ca[l] * cb[l];
        }
    }
    hsum(acc)
}

/// `Σ a[i]`; `a.len()` a multiple of [`LANES`].
#[inline(always)]
pub fn sum(a: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    for ca in a.chunks_exact(LANES) {
        for l in 0..LANES {
            acc[l] += ca[l];
        }
    }
    hsum(acc)
}

/// `y += s·x`.
#[inline(always)]
pub fn axpy(y: &mut [f32], s: f32, x: &[f32]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += s * *x;
    }
}

/// `eˣ` for the softmax and the ELU, branch-free so a loop of it vectorises.
///
/// Cephes' single-precision polynomial after the range reduction x = n·ln2 + r (relative error
/// below 2·10⁻⁷ on [−87, 88]); below −87.3 the result flushes to 0, above 88 it saturates at e⁸⁸.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const C1: f32 = 0.693_359_4;
    const C2: f32 = -2.121_944_4e-4;
    let under = x < -87.336_54;
    let x = x.clamp(-87.336_54, 88.0);
    let n = (x * LOG2E + 0.5).floor();
    let r = x - n * C1 - n * C2;
    let r2 = r * r;
    let mut p = 1.987_569_1e-4f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 5.000_000_1e-1;
    let y = p * r2 + r + 1.0;
    let bits = ((n as i32 + 127) as u32) << 23;
    let v = y * f32::from_bits(bits);
    if under { 0.0 } else { v }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_is_accurate() {
        let mut worst = 0.0f64;
        let mut x = -87.0f32;
        while x < 88.0 {
            let want = (x as f64).exp();
            let got = vectorize(|| exp(x)) as f64;
            worst = worst.max(((got - want) / want).abs());
            x += 0.0137;
        }
        assert!(worst < 3e-7, "relative error {worst}");
        assert_eq!(exp(-1e9), 0.0);
        assert_eq!(exp(0.0), 1.0);
    }

    #[test]
    fn reductions_fixed_order() {
        let a: Vec<f32> = (0..64).map(|i| i as f32 * 0.5).collect();
        let b: Vec<f32> = (0..64).map(|i| 1.0 - i as f32 * 0.01).collect();
        let want: f32 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
        assert!((dot(&a, &b) - want).abs() < 1e-3);
        assert_eq!(sum(&a), 1008.0);
        assert_eq!(vectorize(|| dot(&a, &b)).to_bits(), dot(&a, &b).to_bits());
    }
}
