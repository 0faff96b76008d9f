//! The building blocks of `MODEL.md`: Linear, LayerNorm, MLP, the two-layer heads, and the
//! post-attention tail of a Block. Attention itself lives in [`crate::attention`].
//!
//! Every layer works on row-major matrices of many rows at once (agents × modes × neighbours):
//! the products go to faer as one tall GEMM each ([`crate::linalg::xwt`]); the element-wise
//! parts (bias, LayerNorm, ReLU, residual) are single passes in [`crate::simd`] style. Layers
//! borrow their scratch from the caller, so nothing here allocates after construction.

// Unsafe only where allowed explicitly (`simd_kernel!` expansions, documented).
#![deny(unsafe_code)]

use vigil_interfaces::caps::HIDDEN;

use crate::linalg::xwt;
use crate::simd::V8;
use crate::weights::{LoadError, Weights};

const D: usize = HIDDEN;
/// LayerNorm epsilon of `MODEL.md`.
pub const LN_EPS: f32 = 1e-5;

/// `y = x·Wᵀ + b`, `W` `[out, in]` as in PyTorch.
#[derive(Debug, Clone)]
pub struct Linear {
    pub w: Vec<f32>,
    pub b: Vec<f32>,
    pub inp: usize,
    pub out: usize,
}

impl Linear {
    /// `prefix.weight`, `prefix.bias` of checked weights.
    pub fn load(w: &Weights, prefix: &str) -> Result<Self, LoadError> {
        let name = format!("{prefix}.weight");
        let t = w
            .tensors
            .get(&name)
            .ok_or(LoadError::MissingTensor { name: name.clone() })?;
        let (out, inp) = match t.shape.as_slice() {
            [o, i] => (*o, *i),
            s => {
                return Err(LoadError::Shape {
                    name,
                    found: s.to_vec(),
                    expected: vec![0, 0],
                });
            }
        };
        let b = w.get(&format!("{prefix}.bias"))?.to_vec();
        Ok(Self {
            w: t.data.clone(),
            b,
            inp,
            out,
        })
    }

    /// `y[m×out] = x[m×in]·Wᵀ + b`; row strides `ldx`, `ldy`.
    pub fn forward(&self, x: &[f32], ldx: usize, y: &mut [f32], ldy: usize, m: usize) {
        fill_rows(y, ldy, m, &self.b);
        xwt(
            y, ldy, x, ldx, &self.w, self.inp, m, self.inp, self.out, true,
        );
    }

    /// `y[m×out] = x[m×in]·Wᵀ` without the bias (a following pass adds it).
    pub fn forward_raw(&self, x: &[f32], ldx: usize, y: &mut [f32], ldy: usize, m: usize) {
        xwt(
            y, ldy, x, ldx, &self.w, self.inp, m, self.inp, self.out, false,
        );
    }

    /// Columns `cols` of the input only: `y = x·W[:, cols]ᵀ` without bias. Splits a product over
    /// a concatenated input (`[h, n, ŷ/10]` of the decoder's fusion) into its parts.
    pub fn forward_cols(
        &self,
        x: &[f32],
        ldx: usize,
        cols: std::ops::Range<usize>,
        y: &mut [f32],
        ldy: usize,
        m: usize,
        accumulate: bool,
    ) {
        let k = cols.len();
        xwt(
            y,
            ldy,
            x,
            ldx,
            &self.w[cols.start..],
            self.inp,
            m,
            k,
            self.out,
            accumulate,
        );
    }
}

/// Copy `b` into the first `b.len()` columns of `m` rows of stride `ld`.
pub fn fill_rows(y: &mut [f32], ld: usize, m: usize, b: &[f32]) {
    for r in 0..m {
        y[r * ld..r * ld + b.len()].copy_from_slice(b);
    }
}

/// LayerNorm over the last dimension (`HIDDEN`), eps 1e-5, biased variance.
#[derive(Debug, Clone)]
pub struct LayerNorm {
    pub g: Vec<f32>,
    pub b: Vec<f32>,
}

/// First pass of one row of `HIDDEN`: `t = x + y + bias` (absent terms skipped; `t` written back
/// to `x` when it differs), and its mean and biased variance (two-pass, like PyTorch).
#[inline(always)]
fn ln_stats<V: V8>(x: &mut [f32], y: Option<&[f32]>, bias: Option<&[f32]>) -> (f32, f32) {
    const NV: usize = D / 8;
    let mut v = [V::splat(0.0); NV];
    for (i, vi) in v.iter_mut().enumerate() {
        let mut t = V::load(&x[8 * i..]);
        match (y, bias) {
            (Some(y), Some(c)) => t = t.add(V::load(&y[8 * i..]).add(V::load(&c[8 * i..]))),
            (Some(y), None) => t = t.add(V::load(&y[8 * i..])),
            (None, Some(c)) => t = t.add(V::load(&c[8 * i..])),
            (None, None) => {}
        }
        if y.is_some() || bias.is_some() {
            t.store(&mut x[8 * i..]);
        }
        *vi = t;
    }
    let mut s = [V::splat(0.0); NV / 2];
    for (i, si) in s.iter_mut().enumerate() {
        *si = v[2 * i].add(v[2 * i + 1]);
    }
    let tot = s[0].add(s[1]).add(s[2].add(s[3]));
    let mean = tot.hsum() / D as f32;
    let mv = V::splat(mean);
    for vi in v.iter_mut() {
        *vi = vi.sub(mv);
    }
    let mut even = v[0].mul(v[0]);
    let mut odd = v[1].mul(v[1]);
    for i in 1..NV / 2 {
        even = v[2 * i].fma(v[2 * i], even);
        odd = v[2 * i + 1].fma(v[2 * i + 1], odd);
    }
    (mean, even.add(odd).hsum() / D as f32)
}

/// `x ← LN(x + y + bias)` (then ReLU) on `m` rows of stride `ld` (`y` dense, stride `HIDDEN`).
/// Rows go in groups of 8 so the square roots and divisions of a group are one vector
/// operation instead of a serial latency chain per row.
#[inline(always)]
fn ln_many<V: V8>(
    x: &mut [f32],
    ld: usize,
    m: usize,
    y: Option<&[f32]>,
    bias: Option<&[f32]>,
    g: &[f32],
    b: &[f32],
    relu: bool,
) {
    let zero = V::splat(0.0);
    let mut r0 = 0;
    while r0 < m {
        let nb = (m - r0).min(8);
        let mut mean = [0.0f32; 8];
        let mut var = [1.0f32; 8];
        for j in 0..nb {
            let r = r0 + j;
            let yr = y.map(|y| &y[r * D..(r + 1) * D]);
            (mean[j], var[j]) = ln_stats::<V>(&mut x[r * ld..r * ld + D], yr, bias);
        }
        let mut rstd = [0.0f32; 8];
        V::splat(1.0)
            .div(V::load(&var).add(V::splat(LN_EPS)).sqrt())
            .store(&mut rstd);
        for j in 0..nb {
            let row = &mut x[(r0 + j) * ld..(r0 + j) * ld + D];
            let (mv, rv) = (V::splat(mean[j]), V::splat(rstd[j]));
            for i in 0..D / 8 {
                let mut o = V::load(&row[8 * i..])
                    .sub(mv)
                    .mul(rv)
                    .fma(V::load(&g[8 * i..]), V::load(&b[8 * i..]));
                if relu {
                    o = o.max(zero);
                }
                o.store(&mut row[8 * i..]);
            }
        }
        r0 += nb;
    }
}
const _: () = assert!(
    D == 64,
    "ln_stats' reduction tree is written for 8 blocks of 8"
);

impl LayerNorm {
    /// `prefix.weight`, `prefix.bias`.
    pub fn load(w: &Weights, prefix: &str) -> Result<Self, LoadError> {
        Ok(Self {
            g: w.get(&format!("{prefix}.weight"))?.to_vec(),
            b: w.get(&format!("{prefix}.bias"))?.to_vec(),
        })
    }

    /// `x ← LN(x)` on `m` rows of stride `ld` (optionally followed by ReLU).
    pub fn apply(&self, x: &mut [f32], ld: usize, m: usize, relu: bool) {
        ln_rows(x, ld, m, None, &self.g, &self.b, relu);
    }

    /// `x ← LN(x + bias)` (then ReLU if asked): a Linear's bias folded into the norm's pass.
    pub fn apply_biased(&self, x: &mut [f32], ld: usize, m: usize, bias: &[f32], relu: bool) {
        ln_rows(x, ld, m, Some(bias), &self.g, &self.b, relu);
    }

    /// `x ← LN(x + (y + bias))` on `m` dense rows of `HIDDEN`: the residual of a post-norm
    /// block, `y` a Linear's output without its bias.
    pub fn residual(&self, x: &mut [f32], y: &[f32], bias: Option<&[f32]>, m: usize) {
        ln_residual_rows(x, y, bias, m, &self.g, &self.b);
    }
}

crate::simd_kernel! {
    fn ln_rows<V>(x: &mut [f32], ld: usize, m: usize, bias: Option<&[f32]>, g: &[f32], b: &[f32], relu: bool) {
        ln_many::<V>(x, ld, m, None, bias, g, b, relu);
    }
}

crate::simd_kernel! {
    fn ln_residual_rows<V>(x: &mut [f32], y: &[f32], bias: Option<&[f32]>, m: usize, g: &[f32], b: &[f32]) {
        ln_many::<V>(x, D, m, Some(y), bias, g, b, false);
    }
}

crate::simd_kernel! {
    /// `x ← max(x + bias, 0)` on `m` rows of `bias.len()` (a multiple of 8), stride `ld`.
    pub fn bias_relu_rows<V>(x: &mut [f32], ld: usize, m: usize, bias: &[f32]) {
        let zero = V::splat(0.0);
        for r in 0..m {
            let row = &mut x[r * ld..r * ld + bias.len()];
            for i in 0..bias.len() / 8 {
                V::load(&row[8 * i..]).add(V::load(&bias[8 * i..])).max(zero).store(&mut row[8 * i..]);
            }
        }
    }
}

/// `nn.Sequential(Linear(in, D), LayerNorm(D), ReLU, Linear(D, D))`.
#[derive(Debug, Clone)]
pub struct Mlp {
    pub l0: Linear,
    pub ln: LayerNorm,
    pub l3: Linear,
}

impl Mlp {
    pub fn load(w: &Weights, prefix: &str) -> Result<Self, LoadError> {
        Ok(Self {
            l0: Linear::load(w, &format!("{prefix}.0"))?,
            ln: LayerNorm::load(w, &format!("{prefix}.1"))?,
            l3: Linear::load(w, &format!("{prefix}.3"))?,
        })
    }

    /// The first half: `hid[m×D] = ReLU(LN(x·W0ᵀ + b0))`.
    pub fn hidden(&self, x: &[f32], ldx: usize, hid: &mut [f32], m: usize) {
        self.l0.forward_raw(x, ldx, hid, D, m);
        self.ln.apply_biased(hid, D, m, &self.l0.b, true);
    }

    /// `y[m×D] = MLP(x)`, `hid` scratch of `m×D`.
    pub fn forward(&self, x: &[f32], ldx: usize, hid: &mut [f32], y: &mut [f32], m: usize) {
        self.hidden(x, ldx, hid, m);
        self.l3.forward(hid, D, y, D, m);
    }
}

/// `nn.Sequential(Linear(D, H), ReLU, Linear(H, out))`: the FFN of a Block, the decoder heads.
#[derive(Debug, Clone)]
pub struct TwoLayer {
    pub l0: Linear,
    pub l2: Linear,
}

impl TwoLayer {
    pub fn load(w: &Weights, prefix: &str) -> Result<Self, LoadError> {
        Ok(Self {
            l0: Linear::load(w, &format!("{prefix}.0"))?,
            l2: Linear::load(w, &format!("{prefix}.2"))?,
        })
    }

    /// `y[m×out] = l2(ReLU(l0(x)))`; `x` dense `m×D`, `hid` scratch `m×l0.out`.
    pub fn forward(&self, x: &[f32], hid: &mut [f32], y: &mut [f32], ldy: usize, m: usize) {
        let h = self.l0.out;
        self.l0.forward_raw(x, self.l0.inp, hid, h, m);
        bias_relu_rows(hid, h, m, &self.l0.b);
        self.l2.forward(hid, h, y, ldy, m);
    }
}

/// What follows the attention in a post-norm Block:
/// `x ← norm1(x + o(a)); x ← norm2(x + ffn(x))`.
#[derive(Debug, Clone)]
pub struct Tail {
    pub o: Linear,
    pub norm1: LayerNorm,
    pub ffn: TwoLayer,
    pub norm2: LayerNorm,
}

impl Tail {
    /// The tail of Block `prefix`.
    pub fn load(w: &Weights, prefix: &str) -> Result<Self, LoadError> {
        Ok(Self {
            o: Linear::load(w, &format!("{prefix}.attn.o"))?,
            norm1: LayerNorm::load(w, &format!("{prefix}.norm1"))?,
            ffn: TwoLayer::load(w, &format!("{prefix}.ffn"))?,
            norm2: LayerNorm::load(w, &format!("{prefix}.norm2"))?,
        })
    }

    /// Apply to `m` dense rows: `att` is the attention output before `o` (`m×D`), consumed;
    /// `tmp` `m×D` and `hid` `m×2D` scratch.
    pub fn forward(&self, x: &mut [f32], att: &[f32], tmp: &mut [f32], hid: &mut [f32], m: usize) {
        self.o.forward_raw(att, D, tmp, D, m);
        self.after_o(x, tmp, hid, m);
    }

    /// The tail from `tmp = o(a) − o.bias` on (the bias is added here): rows whose attention is
    /// known to be `o.bias` (no valid key) pass `tmp = 0` and skip the `o` product.
    pub fn after_o(&self, x: &mut [f32], tmp: &mut [f32], hid: &mut [f32], m: usize) {
        self.norm1.residual(x, tmp, Some(&self.o.b), m);
        let f = &self.ffn;
        f.l0.forward_raw(x, D, hid, f.l0.out, m);
        bias_relu_rows(hid, f.l0.out, m, &f.l0.b);
        f.l2.forward_raw(hid, f.l0.out, tmp, D, m);
        self.norm2.residual(x, tmp, Some(&f.l2.b), m);
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A Linear with given weights.
    pub fn lin(w: Vec<f32>, b: Vec<f32>, inp: usize, out: usize) -> Linear {
        Linear { w, b, inp, out }
    }

    #[test]
    fn linear_by_hand() {
        let l = lin(
            vec![1.0, 2.0, 0.0, -1.0, 0.5, 0.5],
            vec![10.0, 20.0, 30.0],
            2,
            3,
        );
        let x = [1.0, 1.0, 2.0, 4.0];
        let mut y = [0.0; 6];
        l.forward(&x, 2, &mut y, 3, 2);
        assert_eq!(y, [13.0, 19.0, 31.0, 20.0, 16.0, 33.0]);
    }

    #[test]
    fn layer_norm_by_hand() {
        // Row 0..64 → mean 31.5, biased var (64²−1)/12 = 341.25.
        let ln = LayerNorm {
            g: vec![2.0; D],
            b: vec![1.0; D],
        };
        let mut x: Vec<f32> = (0..D).map(|i| i as f32).collect();
        ln.apply(&mut x, D, 1, false);
        let rstd = 1.0 / (341.25f64 + 1e-5).sqrt();
        for (i, v) in x.iter().enumerate() {
            let want = (i as f64 - 31.5) * rstd * 2.0 + 1.0;
            assert!((*v as f64 - want).abs() < 1e-5, "{i}: {v} vs {want}");
        }
        let mut y = vec![0.0f32; D];
        y[0] = -5.0;
        let mut z = y.clone();
        ln.apply(&mut z, D, 1, true);
        assert!(z.iter().all(|v| *v >= 0.0));
        // A constant row normalises to the bias.
        let mut c = vec![3.0f32; D];
        ln.apply(&mut c, D, 1, false);
        assert!(c.iter().all(|v| (*v - 1.0).abs() < 1e-6));
    }

    #[test]
    fn mlp_by_hand() {
        // in = 1: l0 = identity into lane 0 and −x into lane 1, rest 0.
        let mut w0 = vec![0.0; D];
        w0[0] = 1.0;
        w0[1] = -1.0;
        let ln = LayerNorm {
            g: vec![1.0; D],
            b: vec![0.0; D],
        };
        let mut w3 = vec![0.0; D * D];
        w3[0] = 1.0; // out 0 = hidden 0
        let m = Mlp {
            l0: lin(w0, vec![0.0; D], 1, D),
            ln,
            l3: lin(w3, vec![0.5; D], D, D),
        };
        let x = [2.0f32];
        let mut hid = vec![0.0; D];
        let mut y = vec![0.0; D];
        m.forward(&x, 1, &mut hid, &mut y, 1);
        // hidden = [2, -2, 0…]: mean 0, var 8/64, LN → [2/√(1/8), …], ReLU keeps lane 0.
        let want = 2.0 / (8.0f32 / 64.0 + 1e-5).sqrt();
        assert!((hid[0] - want).abs() < 1e-4 && hid[1] == 0.0);
        assert!((y[0] - (want + 0.5)).abs() < 1e-4 && y[1] == 0.5);
    }
}
