//! 16-lane vectors for the hottest kernel (the decoder's fused edge attention), on AVX-512.
//!
//! The edge kernel is instruction-bound: a `HIDDEN` row is 8 AVX2 vectors but 4 AVX-512 ones,
//! so on CPUs with AVX-512 it runs a 16-lane version ([`crate::attention`] picks it from
//! [`crate::simd::level`]). [`V16`] mirrors [`V8`] with a fold to 8 lanes for
//! the reductions; [`Emu16`] emulates `Avx512` bit for bit (a test checks), so the 16-lane
//! kernel is as deterministic as the 8-lane one. Its sums group differently from the 8-lane
//! kernel's, so the two paths agree to rounding, not to the bit.

// Unsafe only where allowed explicitly (`simd_kernel!` expansions, documented).
#![deny(unsafe_code)]

use crate::simd::{Emu, V8};

/// Sixteen f32 lanes; `Half` is the 8-lane type of the same instruction set.
///
/// # Safety
/// As [`V8`]: the AVX-512 implementation exists only inside functions compiled for, and called
/// on CPUs with, AVX-512F/VL (`__avx512_type!`).
#[allow(unsafe_code)]
pub unsafe trait V16: Copy {
    type Half: V8;
    fn load(s: &[f32]) -> Self;
    fn store(self, s: &mut [f32]);
    fn splat(x: f32) -> Self;
    fn mul(self, o: Self) -> Self;
    fn fma(self, a: Self, b: Self) -> Self;
    fn max(self, o: Self) -> Self;
    /// Lanes 0..8 + lanes 8..16.
    fn fold(self) -> Self::Half;
}

/// Portable emulation of `Avx512`.
#[derive(Clone, Copy)]
pub struct Emu16([f32; 16]);

// SAFETY: plain Rust.
#[allow(unsafe_code)]
unsafe impl V16 for Emu16 {
    type Half = Emu;
    #[inline(always)]
    fn load(s: &[f32]) -> Self {
        let mut a = [0.0; 16];
        a.copy_from_slice(&s[..16]);
        Emu16(a)
    }
    #[inline(always)]
    fn store(self, s: &mut [f32]) {
        s[..16].copy_from_slice(&self.0);
    }
    #[inline(always)]
    fn splat(x: f32) -> Self {
        Emu16([x; 16])
    }
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        Emu16(std::array::from_fn(|l| self.0[l] * o.0[l]))
    }
    #[inline(always)]
    fn fma(self, a: Self, b: Self) -> Self {
        Emu16(std::array::from_fn(|l| self.0[l].mul_add(a.0[l], b.0[l])))
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        Emu16(std::array::from_fn(|l| {
            if self.0[l] > o.0[l] {
                self.0[l]
            } else {
                o.0[l]
            }
        }))
    }
    #[inline(always)]
    fn fold(self) -> Emu {
        let a: [f32; 8] = std::array::from_fn(|l| self.0[l] + self.0[l + 8]);
        Emu::load(&a)
    }
}

/// Declares `Avx512`, the AVX-512 implementation of [`V16`] with half type `$half` (an `Avx2`
/// declared by [`__avx2_type!`](crate::__avx2_type) in the same scope), *inside the function
/// that expands it*: only in functions compiled for AVX-512F/VL and called after `level()`
/// detected them (see `crate::simd`'s soundness note). Not for other use.
#[doc(hidden)]
#[macro_export]
macro_rules! __avx512_type {
    ($half:ident) => {
        /// AVX-512 lanes, only inside this feature-gated function.
        #[derive(Clone, Copy)]
        struct Avx512(__m512);

        // SAFETY: this type exists only inside a function compiled for AVX-512F/VL and called
        // after their runtime detection; loads and stores are bounds-checked by slicing.
        #[allow(unsafe_code)]
        unsafe impl $crate::simd16::V16 for Avx512 {
            type Half = $half;
            #[inline(always)]
            fn load(s: &[f32]) -> Self {
                let s = &s[..16];
                unsafe { Avx512(_mm512_loadu_ps(s.as_ptr())) }
            }
            #[inline(always)]
            fn store(self, s: &mut [f32]) {
                let s = &mut s[..16];
                unsafe { _mm512_storeu_ps(s.as_mut_ptr(), self.0) }
            }
            #[inline(always)]
            fn splat(x: f32) -> Self {
                unsafe { Avx512(_mm512_set1_ps(x)) }
            }
            #[inline(always)]
            fn mul(self, o: Self) -> Self {
                unsafe { Avx512(_mm512_mul_ps(self.0, o.0)) }
            }
            #[inline(always)]
            fn fma(self, a: Self, b: Self) -> Self {
                unsafe { Avx512(_mm512_fmadd_ps(self.0, a.0, b.0)) }
            }
            #[inline(always)]
            fn max(self, o: Self) -> Self {
                unsafe { Avx512(_mm512_max_ps(self.0, o.0)) }
            }
            #[inline(always)]
            fn fold(self) -> $half {
                unsafe {
                    let lo = _mm512_castps512_ps256(self.0);
                    let hi =
                        _mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(_mm512_castps_pd(self.0)));
                    $half(_mm256_add_ps(lo, hi))
                }
            }
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx512_lanes_match_emulation() {
        if crate::simd::level() != crate::simd::Level::Avx512Vl {
            return;
        }
        #[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
        #[allow(unsafe_code)]
        fn ops(a: &[f32], b: &[f32], out: &mut [f32]) {
            crate::__avx2_type!();
            crate::__avx512_type!(Avx2);
            let (x, y) = (Avx512::load(a), Avx512::load(b));
            x.fma(y, x.mul(y)).max(y).store(out);
            x.fold().store(&mut out[16..]);
        }
        let a: Vec<f32> = (0..16).map(|i| (i as f32 * 0.37).sin() * 3.0).collect();
        let b: Vec<f32> = (0..16).map(|i| (i as f32 * 1.3).cos() + 0.1).collect();
        let mut fast = [0.0f32; 24];
        // SAFETY: level() said the CPU has the features.
        #[allow(unsafe_code)]
        unsafe {
            ops(&a, &b, &mut fast)
        };
        let mut emu = [0.0f32; 24];
        let (x, y) = (Emu16::load(&a), Emu16::load(&b));
        x.fma(y, x.mul(y)).max(y).store(&mut emu);
        x.fold().store(&mut emu[16..]);
        assert_eq!(fast.map(f32::to_bits), emu.map(f32::to_bits));
    }
}
