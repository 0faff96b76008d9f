//! Element-wise kernels on 8-lane vectors, run under AVX2/FMA when the CPU has it.
//!
//! The workspace builds for baseline x86-64, so plain loops get SSE2 at best — and LLVM
//! scalarised the LayerNorm reductions outright (measured: 3× slower). Kernels are therefore
//! written once, generically over [`V8`], and [`simd_kernel!`](crate::simd_kernel) compiles
//! each for `Avx2` (intrinsics) inside `#[target_feature(enable = "avx2,fma")]` — once more
//! with AVX-512VL encodings (32 registers, same operations) — and for [`Emu`] (an `[f32; 8]`
//! emulation) on other CPUs; [`level`] picks one per process.
//!
//! Soundness: `Avx2`'s methods are safe and execute AVX2 instructions, so the type must not
//! exist on a CPU without AVX2. It is therefore declared *inside* each feature-gated function
//! that `simd_kernel!` calls after runtime detection (`__avx2_type!`): no other code can name,
//! construct or receive one. The unsafe code of the crate is that macro, `simd16`'s AVX-512 twin
//! and one `copy_nonoverlapping` in `dataset`; every other module forbids or denies unsafe.
//!
//! Determinism and parity: [`Emu`] performs exactly the operations of `Avx2` in the same order
//! (fused multiply-add via `f32::mul_add`, the same horizontal-sum tree), so both give the same
//! bits (a test runs both and compares), and every reduction has a fixed order: two runs are
//! bit-identical. The one 16-lane kernel ([`crate::simd16`]) agrees with them to rounding.

// Unsafe only where allowed explicitly (`simd_kernel!` expansions, documented).
#![deny(unsafe_code)]

/// Whether this CPU runs the AVX2 + FMA versions of the kernels.
#[inline(always)]
pub fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The instruction set the kernels run with on this CPU.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    Baseline,
    Avx2,
    Avx512Vl,
}

/// [`Level`] of this CPU (`VIGIL_SIMD=avx2|baseline` caps it, for tests and comparisons).
#[inline(always)]
pub fn level() -> Level {
    use std::sync::atomic::{AtomicU8, Ordering};
    static LEVEL: AtomicU8 = AtomicU8::new(0);
    match LEVEL.load(Ordering::Relaxed) {
        1 => Level::Baseline,
        2 => Level::Avx2,
        3 => Level::Avx512Vl,
        _ => {
            let mut l = if !has_avx2() {
                Level::Baseline
            } else if has_avx512vl() {
                Level::Avx512Vl
            } else {
                Level::Avx2
            };
            match std::env::var("VIGIL_SIMD").as_deref() {
                Ok("baseline") => l = Level::Baseline,
                Ok("avx2") if l != Level::Baseline => l = Level::Avx2,
                _ => {}
            }
            LEVEL.store(l as u8 + 1, Ordering::Relaxed);
            l
        }
    }
}

fn has_avx512vl() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512vl")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Eight f32 lanes.
///
/// # Safety
/// An implementation's safe methods may execute CPU instructions beyond baseline x86-64; it must
/// then make sure no value of it exists on a CPU without them. The AVX2 implementation does so
/// by being declared only inside the feature-gated functions of
/// [`simd_kernel!`](crate::simd_kernel) (see `__avx2_type!`); [`Emu`] is plain Rust.
#[allow(unsafe_code)]
pub unsafe trait V8: Copy {
    /// Lanes `s[0..8]` (panics if `s` is shorter).
    fn load(s: &[f32]) -> Self;
    fn store(self, s: &mut [f32]);
    fn splat(x: f32) -> Self;
    fn add(self, o: Self) -> Self;
    fn sub(self, o: Self) -> Self;
    fn mul(self, o: Self) -> Self;
    /// `self·a + b`, rounded once.
    fn fma(self, a: Self, b: Self) -> Self;
    fn max(self, o: Self) -> Self;
    fn min(self, o: Self) -> Self;
    fn div(self, o: Self) -> Self;
    fn sqrt(self) -> Self;
    fn floor(self) -> Self;
    /// 2ⁿ for lanes holding integers n in [−126, 127].
    fn pow2(self) -> Self;
    /// Per lane: `yes` where `self < bound`, else `no`.
    fn select_lt(self, bound: Self, yes: Self, no: Self) -> Self;
    /// ((l0+l4)+(l2+l6)) + ((l1+l5)+(l3+l7)).
    fn hsum(self) -> f32;
    /// The same tree with `max`.
    fn hmax(self) -> f32;
    /// The four lane sums of `a, b, c, d` through `hadd` trees:
    /// x ↦ ((x0+x1)+(x2+x3)) + ((x4+x5)+(x6+x7)).
    fn hsum4(a: Self, b: Self, c: Self, d: Self) -> [f32; 4];
    /// Lane j = the lane sum of `v[j]`, same tree as [`V8::hsum4`].
    fn hsum8(v: [Self; 8]) -> Self;
}

/// The portable emulation of [`Avx2`], bit for bit.
#[derive(Clone, Copy)]
pub struct Emu([f32; 8]);

// SAFETY: plain Rust, no CPU features.
#[allow(unsafe_code)]
unsafe impl V8 for Emu {
    #[inline(always)]
    fn load(s: &[f32]) -> Self {
        let mut a = [0.0; 8];
        a.copy_from_slice(&s[..8]);
        Emu(a)
    }
    #[inline(always)]
    fn store(self, s: &mut [f32]) {
        s[..8].copy_from_slice(&self.0);
    }
    #[inline(always)]
    fn splat(x: f32) -> Self {
        Emu([x; 8])
    }
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        Emu(std::array::from_fn(|l| self.0[l] + o.0[l]))
    }
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        Emu(std::array::from_fn(|l| self.0[l] - o.0[l]))
    }
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        Emu(std::array::from_fn(|l| self.0[l] * o.0[l]))
    }
    #[inline(always)]
    fn fma(self, a: Self, b: Self) -> Self {
        Emu(std::array::from_fn(|l| self.0[l].mul_add(a.0[l], b.0[l])))
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        // `maxps` semantics: the second operand when either is NaN or both are zero.
        Emu(std::array::from_fn(|l| {
            if self.0[l] > o.0[l] {
                self.0[l]
            } else {
                o.0[l]
            }
        }))
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        // `minps` semantics: the second operand when either is NaN or both are zero.
        Emu(std::array::from_fn(|l| {
            if self.0[l] < o.0[l] {
                self.0[l]
            } else {
                o.0[l]
            }
        }))
    }
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        Emu(std::array::from_fn(|l| self.0[l] / o.0[l]))
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        Emu(self.0.map(f32::sqrt))
    }
    #[inline(always)]
    fn floor(self) -> Self {
        Emu(self.0.map(f32::floor))
    }
    #[inline(always)]
    fn pow2(self) -> Self {
        Emu(self
            .0
            .map(|n| f32::from_bits(((n as i32 + 127) as u32) << 23)))
    }
    #[inline(always)]
    fn select_lt(self, bound: Self, yes: Self, no: Self) -> Self {
        Emu(std::array::from_fn(|l| {
            if self.0[l] < bound.0[l] {
                yes.0[l]
            } else {
                no.0[l]
            }
        }))
    }
    #[inline(always)]
    fn hsum(self) -> f32 {
        let a = self.0;
        let s4 = [a[0] + a[4], a[1] + a[5], a[2] + a[6], a[3] + a[7]];
        let s2 = [s4[0] + s4[2], s4[1] + s4[3]];
        s2[0] + s2[1]
    }
    #[inline(always)]
    fn hsum4(a: Self, b: Self, c: Self, d: Self) -> [f32; 4] {
        let t = |x: [f32; 8]| ((x[0] + x[1]) + (x[2] + x[3])) + ((x[4] + x[5]) + (x[6] + x[7]));
        [t(a.0), t(b.0), t(c.0), t(d.0)]
    }
    #[inline(always)]
    fn hsum8(v: [Self; 8]) -> Self {
        let t = |x: [f32; 8]| ((x[0] + x[1]) + (x[2] + x[3])) + ((x[4] + x[5]) + (x[6] + x[7]));
        Emu(v.map(|e| t(e.0)))
    }
    #[inline(always)]
    fn hmax(self) -> f32 {
        let m = |x: f32, y: f32| if x > y { x } else { y };
        let a = self.0;
        let s4 = [m(a[0], a[4]), m(a[1], a[5]), m(a[2], a[6]), m(a[3], a[7])];
        let s2 = [m(s4[0], s4[2]), m(s4[1], s4[3])];
        m(s2[0], s2[1])
    }
}

/// Declares `Avx2`, the AVX2 + FMA implementation of [`V8`], *inside the function that expands
/// it* (an item in a function body cannot be named outside it). [`simd_kernel!`] expands it
/// only in its `#[target_feature(enable = "avx2,fma")]` functions, which it calls only after
/// [`level`] detected the features: so an `Avx2` value exists only where the CPU has them, and
/// its safe methods cannot run anywhere else. Not for other use.
#[doc(hidden)]
#[macro_export]
macro_rules! __avx2_type {
    () => {
        #[allow(unused_imports)]
        use core::arch::x86_64::*;

        /// AVX2 lanes, only inside this feature-gated function (see `__avx2_type!`).
        #[derive(Clone, Copy)]
        struct Avx2(__m256);

        // SAFETY: this type exists only inside a function compiled for AVX2 + FMA and called
        // after their runtime detection (`simd_kernel!`), so every intrinsic below runs on a CPU
        // that has them; every load/store is bounds-checked by slicing.
        #[allow(unsafe_code)]
        unsafe impl $crate::simd::V8 for Avx2 {
            #[inline(always)]
            fn load(s: &[f32]) -> Self {
                let s = &s[..8];
                unsafe { Avx2(_mm256_loadu_ps(s.as_ptr())) }
            }
            #[inline(always)]
            fn store(self, s: &mut [f32]) {
                let s = &mut s[..8];
                unsafe { _mm256_storeu_ps(s.as_mut_ptr(), self.0) }
            }
            #[inline(always)]
            fn splat(x: f32) -> Self {
                unsafe { Avx2(_mm256_set1_ps(x)) }
            }
            #[inline(always)]
            fn add(self, o: Self) -> Self {
                unsafe { Avx2(_mm256_add_ps(self.0, o.0)) }
            }
            #[inline(always)]
            fn sub(self, o: Self) -> Self {
                unsafe { Avx2(_mm256_sub_ps(self.0, o.0)) }
            }
            #[inline(always)]
            fn mul(self, o: Self) -> Self {
                unsafe { Avx2(_mm256_mul_ps(self.0, o.0)) }
            }
            #[inline(always)]
            fn fma(self, a: Self, b: Self) -> Self {
                unsafe { Avx2(_mm256_fmadd_ps(self.0, a.0, b.0)) }
            }
            #[inline(always)]
            fn max(self, o: Self) -> Self {
                unsafe { Avx2(_mm256_max_ps(self.0, o.0)) }
            }
            #[inline(always)]
            fn min(self, o: Self) -> Self {
                unsafe { Avx2(_mm256_min_ps(self.0, o.0)) }
            }
            #[inline(always)]
            fn div(self, o: Self) -> Self {
                unsafe { Avx2(_mm256_div_ps(self.0, o.0)) }
            }
            #[inline(always)]
            fn sqrt(self) -> Self {
                unsafe { Avx2(_mm256_sqrt_ps(self.0)) }
            }
            #[inline(always)]
            fn floor(self) -> Self {
                unsafe { Avx2(_mm256_floor_ps(self.0)) }
            }
            #[inline(always)]
            fn pow2(self) -> Self {
                unsafe {
                    let n = _mm256_add_epi32(_mm256_cvtps_epi32(self.0), _mm256_set1_epi32(127));
                    Avx2(_mm256_castsi256_ps(_mm256_slli_epi32::<23>(n)))
                }
            }
            #[inline(always)]
            fn select_lt(self, bound: Self, yes: Self, no: Self) -> Self {
                unsafe {
                    Avx2(_mm256_blendv_ps(
                        no.0,
                        yes.0,
                        _mm256_cmp_ps::<_CMP_LT_OQ>(self.0, bound.0),
                    ))
                }
            }
            #[inline(always)]
            fn hsum(self) -> f32 {
                unsafe {
                    let lo = _mm256_castps256_ps128(self.0);
                    let hi = _mm256_extractf128_ps::<1>(self.0);
                    let s4 = _mm_add_ps(lo, hi);
                    let s2 = _mm_add_ps(s4, _mm_movehl_ps(s4, s4));
                    let s1 = _mm_add_ss(s2, _mm_shuffle_ps::<0b01>(s2, s2));
                    _mm_cvtss_f32(s1)
                }
            }
            #[inline(always)]
            fn hsum4(a: Self, b: Self, c: Self, d: Self) -> [f32; 4] {
                unsafe {
                    let h1 = _mm256_hadd_ps(a.0, b.0);
                    let h2 = _mm256_hadd_ps(c.0, d.0);
                    let h3 = _mm256_hadd_ps(h1, h2);
                    let s = _mm_add_ps(_mm256_castps256_ps128(h3), _mm256_extractf128_ps::<1>(h3));
                    let mut out = [0.0f32; 4];
                    _mm_storeu_ps(out.as_mut_ptr(), s);
                    out
                }
            }
            #[inline(always)]
            fn hsum8(v: [Self; 8]) -> Self {
                unsafe {
                    let h01 = _mm256_hadd_ps(v[0].0, v[1].0);
                    let h23 = _mm256_hadd_ps(v[2].0, v[3].0);
                    let h45 = _mm256_hadd_ps(v[4].0, v[5].0);
                    let h67 = _mm256_hadd_ps(v[6].0, v[7].0);
                    let q0 = _mm256_hadd_ps(h01, h23);
                    let q1 = _mm256_hadd_ps(h45, h67);
                    let lo = _mm256_permute2f128_ps::<0x20>(q0, q1);
                    let hi = _mm256_permute2f128_ps::<0x31>(q0, q1);
                    Avx2(_mm256_add_ps(lo, hi))
                }
            }
            #[inline(always)]
            fn hmax(self) -> f32 {
                unsafe {
                    let lo = _mm256_castps256_ps128(self.0);
                    let hi = _mm256_extractf128_ps::<1>(self.0);
                    let s4 = _mm_max_ps(lo, hi);
                    let s2 = _mm_max_ps(s4, _mm_movehl_ps(s4, s4));
                    let s1 = _mm_max_ss(s2, _mm_shuffle_ps::<0b01>(s2, s2));
                    _mm_cvtss_f32(s1)
                }
            }
        }
    };
}

/// `simd_kernel! { pub fn name<V>(args) -> R { body generic over V: V8 } }`.
#[macro_export]
macro_rules! simd_kernel {
    ($(#[$m:meta])* $vis:vis fn $name:ident<$V:ident>($($a:ident : $t:ty),* $(,)?) $(-> $r:ty)? $body:block) => {
        $(#[$m])*
        #[allow(clippy::too_many_arguments)]
        $vis fn $name($($a: $t),*) $(-> $r)? {
            #[inline(always)]
            #[allow(clippy::too_many_arguments)]
            fn imp<$V: $crate::simd::V8>($($a: $t),*) $(-> $r)? $body
            #[cfg(target_arch = "x86_64")]
            #[allow(unsafe_code)]
            {
                /// # Safety
                /// Only on a CPU with AVX2 and FMA.
                #[target_feature(enable = "avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn fast($($a: $t),*) $(-> $r)? {
                    $crate::__avx2_type!();
                    imp::<Avx2>($($a),*)
                }
                /// The same 256-bit code with AVX-512VL encodings: 32 vector registers (fewer
                /// spills) and memory broadcasts; the same operations, so the same bits.
                ///
                /// # Safety
                /// Only on a CPU with AVX2, FMA, AVX-512F and AVX-512VL.
                #[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn fast_vl($($a: $t),*) $(-> $r)? {
                    $crate::__avx2_type!();
                    imp::<Avx2>($($a),*)
                }
                match $crate::simd::level() {
                    // SAFETY: `level()` detected the features each function is compiled for.
                    $crate::simd::Level::Avx512Vl => return unsafe { fast_vl($($a),*) },
                    $crate::simd::Level::Avx2 => return unsafe { fast($($a),*) },
                    $crate::simd::Level::Baseline => {}
                }
            }
            imp::<$crate::simd::Emu>($($a),*)
        }
    };
}

/// `Σ a[i]·b[i]` over whole 8-lane blocks, two accumulators (even / odd blocks).
#[inline(always)]
pub fn dot<V: V8>(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len()) / 8;
    let mut e = V::splat(0.0);
    let mut o = V::splat(0.0);
    let mut i = 0;
    while i + 1 < n {
        e = V::load(&a[8 * i..]).fma(V::load(&b[8 * i..]), e);
        o = V::load(&a[8 * i + 8..]).fma(V::load(&b[8 * i + 8..]), o);
        i += 2;
    }
    if i < n {
        e = V::load(&a[8 * i..]).fma(V::load(&b[8 * i..]), e);
    }
    e.add(o).hsum()
}

/// The four dot products `q[h·D..(h+1)·D]·row` (`D = HIDDEN`) of the heads at once: one
/// accumulator per head, lanes summed by [`V8::hsum4`].
#[inline(always)]
pub fn dot4<V: V8>(q: &[f32], row: &[f32]) -> [f32; 4] {
    const D: usize = vigil_interfaces::HIDDEN;
    let mut acc = [V::splat(0.0); 4];
    for i in 0..D / 8 {
        let r = V::load(&row[8 * i..]);
        for (h, a) in acc.iter_mut().enumerate() {
            *a = V::load(&q[h * D + 8 * i..]).fma(r, *a);
        }
    }
    V::hsum4(acc[0], acc[1], acc[2], acc[3])
}

/// [`dot4`] before the lane sums: one accumulator per head.
#[inline(always)]
pub fn dot4_acc<V: V8>(q: &[f32], row: &[f32]) -> [V; 4] {
    const D: usize = vigil_interfaces::HIDDEN;
    let mut acc = [V::splat(0.0); 4];
    for i in 0..D / 8 {
        let r = V::load(&row[8 * i..]);
        for (h, a) in acc.iter_mut().enumerate() {
            *a = V::load(&q[h * D + 8 * i..]).fma(r, *a);
        }
    }
    acc
}

/// `y += s·x` over whole 8-lane blocks.
#[inline(always)]
pub fn axpy<V: V8>(y: &mut [f32], s: f32, x: &[f32]) {
    let sv = V::splat(s);
    for i in 0..y.len().min(x.len()) / 8 {
        let r = sv.fma(V::load(&x[8 * i..]), V::load(&y[8 * i..]));
        r.store(&mut y[8 * i..]);
    }
}

/// `eˣ` for the softmax and the ELU, branch-free.
///
/// Cephes' single-precision polynomial after the range reduction x = n·ln2 + r (relative error
/// below 2·10⁻⁷ on [−87, 88]); below −87.3 the result flushes to 0, above 88 it saturates at e⁸⁸.
/// Scalar code written without FMA, so it is the same on every CPU.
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
    p = p * r + 0.5;
    let y = p * r2 + r + 1.0;
    let bits = ((n as i32 + 127) as u32) << 23;
    let v = y * f32::from_bits(bits);
    if under { 0.0 } else { v }
}

/// [`exp`] on 8 lanes, the same operations (so the same bits) as the scalar version.
#[inline(always)]
pub fn exp8<V: V8>(x: V) -> V {
    let lo = V::splat(-87.336_54);
    let xc = x.max(lo).min(V::splat(88.0));
    let n = xc
        .mul(V::splat(std::f32::consts::LOG2_E))
        .add(V::splat(0.5))
        .floor();
    let r = xc
        .sub(n.mul(V::splat(0.693_359_4)))
        .sub(n.mul(V::splat(-2.121_944_4e-4)));
    let r2 = r.mul(r);
    let mut p = V::splat(1.987_569_1e-4);
    for c in [
        1.398_199_9e-3,
        8.333_452e-3,
        4.166_579_6e-2,
        1.666_666_5e-1,
        0.5,
    ] {
        p = p.mul(r).add(V::splat(c));
    }
    let y = p.mul(r2).add(r).add(V::splat(1.0));
    x.select_lt(lo, V::splat(0.0), y.mul(n.pow2()))
}

/// Softmax of `s[..n]` in place (`n ≥ 1`; `s` has room up to the next multiple of 8, which is
/// overwritten). Returns the sum of the weights (1 up to rounding).
#[inline(always)]
pub fn softmax<V: V8>(s: &mut [f32], n: usize) -> f32 {
    let nb = n.div_ceil(8);
    s[n..nb * 8].fill(f32::NEG_INFINITY);
    let mut mx = V::load(s);
    for b in 1..nb {
        mx = mx.max(V::load(&s[8 * b..]));
    }
    let mx = V::splat(mx.hmax());
    let mut tot = V::splat(0.0);
    for b in 0..nb {
        let e = exp8(V::load(&s[8 * b..]).sub(mx));
        e.store(&mut s[8 * b..]);
        tot = tot.add(e);
    }
    let inv = V::splat(1.0 / tot.hsum());
    let mut wsum = V::splat(0.0);
    for b in 0..nb {
        let w = V::load(&s[8 * b..]).mul(inv);
        w.store(&mut s[8 * b..]);
        wsum = wsum.add(w);
    }
    wsum.hsum()
}

#[cfg(test)]
mod tests {
    use super::*;

    crate::simd_kernel! { fn dot_k<V>(a: &[f32], b: &[f32]) -> f32 { dot::<V>(a, b) } }
    crate::simd_kernel! { fn exp_k<V>(x: &mut [f32]) { exp8::<V>(V::load(x)).store(x) } }
    crate::simd_kernel! { fn softmax_k<V>(x: &mut [f32], n: usize) -> f32 { softmax::<V>(x, n) } }

    #[test]
    fn vector_exp_and_softmax() {
        let xs = [-100.0f32, -87.0, -10.5, -1.0, 0.0, 0.3, 5.0, 87.9];
        let mut v = xs;
        exp_k(&mut v);
        let mut e = xs;
        exp8::<Emu>(Emu::load(&e)).store(&mut e);
        assert_eq!(v.map(f32::to_bits), e.map(f32::to_bits));
        for (x, y) in xs.iter().zip(v) {
            assert_eq!(y.to_bits(), exp(*x).to_bits(), "{x}");
        }
        let mut s = [
            1.0f32, 2.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 9.0, 9.0, 9.0, 9.0, 9.0, 9.0, 9.0, 9.0,
        ];
        let w = softmax_k(&mut s, 3);
        let z: f64 = [1.0f64, 2.0, 3.0].iter().map(|x| x.exp()).sum();
        for (i, x) in [1.0f64, 2.0, 3.0].iter().enumerate() {
            assert!((s[i] as f64 - x.exp() / z).abs() < 1e-6);
        }
        assert!((w - 1.0).abs() < 1e-6);
        let mut t = [0.5f32; 16];
        assert!(
            (softmax_k(&mut t, 10) - 1.0).abs() < 1e-6 && (t[3] - 0.1).abs() < 1e-6 && t[12] == 0.0
        );
    }

    #[test]
    fn exp_is_accurate() {
        let mut worst = 0.0f64;
        let mut x = -87.0f32;
        while x < 88.0 {
            let want = (x as f64).exp();
            let got = exp(x) as f64;
            worst = worst.max(((got - want) / want).abs());
            x += 0.0137;
        }
        assert!(worst < 3e-7, "relative error {worst}");
        assert_eq!(exp(-1e9), 0.0);
        assert_eq!(exp(0.0), 1.0);
    }

    #[test]
    fn dot_and_axpy() {
        let a: Vec<f32> = (0..64).map(|i| i as f32 * 0.5).collect();
        let b: Vec<f32> = (0..64).map(|i| 1.0 - i as f32 * 0.01).collect();
        let want: f64 = a.iter().zip(&b).map(|(x, y)| *x as f64 * *y as f64).sum();
        assert!((dot::<Emu>(&a, &b) as f64 - want).abs() < 1e-3);
        assert_eq!(
            dot_k(&a, &b).to_bits(),
            dot::<Emu>(&a, &b).to_bits(),
            "AVX2 and emulation agree"
        );
        let mut y = vec![1.0f32; 16];
        axpy::<Emu>(&mut y, 2.0, &a[..16]);
        assert_eq!(y[3], 1.0 + 2.0 * 1.5);
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_lanes_match_emulation() {
        if !has_avx2() {
            return;
        }
        crate::simd_kernel! {
            fn ops<V>(a: &[f32], b: &[f32], out: &mut [f32]) {
                let (x, y) = (V::load(a), V::load(b));
                x.fma(y, x.sub(y)).max(y.mul(x)).add(V::splat(0.25)).store(out);
                out[8] = x.hsum();
            }
        }
        let a = [1.5f32, -2.0, 3.25, 0.1, 1e-3, -7.0, 2.5, 9.0];
        let b = [0.3f32, 4.0, -1.0, 0.7, 3.0, -0.5, 1e4, -2.0];
        let mut fast = [0.0f32; 9];
        ops(&a, &b, &mut fast);
        crate::simd_kernel! {
            fn sums<V>(a: &[f32], b: &[f32]) -> [f32; 4] {
                let (x, y) = (V::load(a), V::load(b));
                V::hsum4(x, y, x.mul(y), y.sub(x))
            }
        }
        let (x, y) = (Emu::load(&a), Emu::load(&b));
        let want = Emu::hsum4(x, y, x.mul(y), y.sub(x));
        assert_eq!(sums(&a, &b).map(f32::to_bits), want.map(f32::to_bits));
        crate::simd_kernel! {
            fn sums8<V>(a: &[f32], b: &[f32], out: &mut [f32]) {
                let (x, y) = (V::load(a), V::load(b));
                V::hsum8([x, y, x.mul(y), y.sub(x), x.add(y), x.mul(x), y.mul(y), x.max(y)]).store(out);
            }
        }
        let mut got = [0.0f32; 8];
        sums8(&a, &b, &mut got);
        let mut want8 = [0.0f32; 8];
        Emu::hsum8([
            x,
            y,
            x.mul(y),
            y.sub(x),
            x.add(y),
            x.mul(x),
            y.mul(y),
            x.max(y),
        ])
        .store(&mut want8);
        assert_eq!(got.map(f32::to_bits), want8.map(f32::to_bits));
        assert_eq!(want8[0], Emu::hsum4(x, y, x, y)[0]);
        let mut emu = [0.0f32; 9];
        let (x, y) = (Emu::load(&a), Emu::load(&b));
        x.fma(y, x.sub(y))
            .max(y.mul(x))
            .add(Emu::splat(0.25))
            .store(&mut emu);
        emu[8] = x.hsum();
        assert_eq!(fast.map(f32::to_bits), emu.map(f32::to_bits));
    }
}
