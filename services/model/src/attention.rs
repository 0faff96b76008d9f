//! Masked multi-head attention Blocks (`MODEL.md`, "Block"), in two equivalent forms.
//!
//! [`Block`] is the textbook form: project keys and values of every key row (one GEMM with
//! `[Wk; Wv]`), score, softmax, weighted sum, then [`Tail`]. The backbone uses it.
//!
//! [`EdgeBlock`] is the same function for a Block whose keys/values are the output of an edge
//! MLP `e = W3·r + b3` (r = ReLU(LN(W0·g + b0))), which is every Block of the decoder. It never
//! forms e, k or v per edge; the products are re-associated onto the query side:
//! - score: q_h·(Wk_h e + bk_h)/4 = (¼ (Wk W3)_hᵀ q_h)·r + const(query, head); a constant
//!   per query and head cancels in the softmax, so only q̃_h = ¼ (Wk W3)_hᵀ q_h is needed;
//! - value: Σ_j w_j v_j,h = (Wv W3)_h (Σ_j w_j r_j) + (Wv b3 + bv)_h Σ_j w_j.
//!
//! Per edge that leaves 4 heads × 2 dot products of `HIDDEN` instead of three `HIDDEN×HIDDEN`
//! products; per query, four small GEMMs. The decoder runs 16 chunks over up to 1584 edges, so
//! this is most of its speed. The products Wk·W3, Wv·W3 are formed once at load in f64.
//!
//! Masking follows `MODEL.md`: masked keys get weight exactly 0, a query without valid keys gets
//! all-zero weights (its attention output is `o.bias`).

// Unsafe only where allowed explicitly (`simd_kernel!` expansions, documented).
#![deny(unsafe_code)]

use vigil_interfaces::caps::HIDDEN;

use crate::layers::{LayerNorm, Linear, Mlp, Tail};
use crate::linalg::xwt;
use crate::simd::{V8, axpy, dot, dot4_acc, exp, softmax};
use crate::simd16::V16;
use crate::weights::{HEAD_DIM, HEADS, LoadError, Weights};

const D: usize = HIDDEN;
/// Most keys of one query in any Block (the route: `MODEL_ROUTE`).
pub const MAX_KEYS: usize = 64;
const _: () = assert!(HEADS == 4, "dot4 scores the heads at once");
const _: () = assert!(
    vigil_interfaces::caps::MODEL_ROUTE <= MAX_KEYS
        && vigil_interfaces::caps::MODEL_AGENTS <= MAX_KEYS
);

/// Which key rows a query attends to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Keys {
    /// Query `r` attends to key rows `r·e .. r·e + e` (its own neighbourhood), mask likewise.
    Grouped(usize),
    /// Every query attends to all `n` key rows, mask `[n]` shared.
    Shared(usize),
}

impl Keys {
    #[inline(always)]
    fn range(self, r: usize) -> std::ops::Range<usize> {
        match self {
            Keys::Grouped(e) => r * e..r * e + e,
            Keys::Shared(n) => 0..n,
        }
    }
}

/// Softmax of `s` over the entries with `valid`, in place; invalid entries get weight 0, and all
/// weights are 0 when none is valid. Returns the sum of the weights.
#[inline(always)]
fn masked_softmax(s: &mut [f32], valid: &[bool]) -> f32 {
    let mut max = f32::NEG_INFINITY;
    for (v, ok) in s.iter().zip(valid) {
        if *ok && *v > max {
            max = *v;
        }
    }
    if max == f32::NEG_INFINITY {
        s.fill(0.0);
        return 0.0;
    }
    let mut total = 0.0f32;
    for (v, ok) in s.iter_mut().zip(valid) {
        let e = if *ok { exp(*v - max) } else { 0.0 };
        *v = e;
        total += e;
    }
    let inv = 1.0 / total;
    let mut wsum = 0.0f32;
    for v in s.iter_mut() {
        *v *= inv;
        wsum += *v;
    }
    wsum
}

/// Scratch of the attention Blocks, sized for the largest call (`rows` queries, `keys` key rows).
#[derive(Debug)]
pub struct Scratch {
    pub q: Vec<f32>,
    pub kv: Vec<f32>,
    pub att: Vec<f32>,
    pub tmp: Vec<f32>,
    pub hid: Vec<f32>,
    pub qt: Vec<f32>,
    pub rbar: Vec<f32>,
    pub wsum: Vec<f32>,
    pub eh: Vec<f32>,
    /// Queries of an [`EdgeBlock`] call that have at least one key, and their inputs.
    pub qrows: Vec<usize>,
    pub xg: Vec<f32>,
    pub og: Vec<f32>,
}

impl Scratch {
    /// Buffers for up to `rows` queries and `keys` key rows.
    pub fn new(rows: usize, keys: usize) -> Self {
        Self {
            q: vec![0.0; rows * D],
            kv: vec![0.0; keys * 2 * D],
            att: vec![0.0; rows * D],
            tmp: vec![0.0; rows * D],
            hid: vec![0.0; rows * 2 * D],
            qt: vec![0.0; rows * HEADS * D],
            rbar: vec![0.0; rows * HEADS * D],
            wsum: vec![0.0; rows * HEADS],
            eh: vec![0.0; keys * D],
            qrows: vec![0; rows],
            xg: vec![0.0; rows * D],
            og: vec![0.0; rows * D],
        }
    }
}

/// A post-norm transformer Block with explicit key/value projections.
#[derive(Debug, Clone)]
pub struct Block {
    pub q: Linear,
    /// `[Wk; Wv]` `[2D, D]` and `[bk; bv]`: one GEMM for keys and values.
    pub kv: Linear,
    pub tail: Tail,
}

impl Block {
    pub fn load(w: &Weights, prefix: &str) -> Result<Self, LoadError> {
        let k = Linear::load(w, &format!("{prefix}.attn.k"))?;
        let v = Linear::load(w, &format!("{prefix}.attn.v"))?;
        let kv = Linear {
            w: [k.w, v.w].concat(),
            b: [k.b, v.b].concat(),
            inp: D,
            out: 2 * D,
        };
        Ok(Self {
            q: Linear::load(w, &format!("{prefix}.attn.q"))?,
            kv,
            tail: Tail::load(w, prefix)?,
        })
    }

    /// `x[m×D] ← Block(x, e, mask)`, `e` the key/value rows (`keys` decides which a query sees),
    /// `mask[j]` 1.0 for a valid key row `j`.
    pub fn forward(
        &self,
        x: &mut [f32],
        m: usize,
        e: &[f32],
        keys: Keys,
        mask: &[f32],
        s: &mut Scratch,
    ) {
        let nk = match keys {
            Keys::Grouped(g) => m * g,
            Keys::Shared(n) => n,
        };
        self.q.forward(x, D, &mut s.q, D, m);
        self.kv.forward(e, D, &mut s.kv, 2 * D, nk);
        block_attention(&s.q, &s.kv, keys, mask, m, &mut s.att);
        // Per (query, key): one score and one weighted sum of HIDDEN.
        let per_query = match keys {
            Keys::Grouped(g) => g,
            Keys::Shared(n) => n,
        };
        crate::linalg::record_kernel((m * per_query * 4 * D) as u64);
        self.tail.forward(x, &s.att, &mut s.tmp, &mut s.hid, m);
    }
}

/// A Block whose keys/values come from an edge MLP, evaluated in the re-associated form (see the
/// module doc). Owns the edge MLP's first layer and LayerNorm; the edge MLP's last Linear is
/// folded into the key and value products.
#[derive(Debug, Clone)]
pub struct EdgeBlock {
    pub edge0: Linear,
    pub edge_ln: LayerNorm,
    pub q: Linear,
    /// Per head h, `[D][HEAD_DIM]` = (¼ Wk_h W3)ᵀ as a Linear weight: q̃_h = q_h · (¼ Wk_h W3).
    pub qk: Vec<f32>,
    /// `Wv·W3` `[D, D]`.
    pub mv: Vec<f32>,
    /// `Wv·b3 + bv` `[D]`.
    pub cv: Vec<f32>,
    pub tail: Tail,
    /// Width of the geometry input.
    pub inp: usize,
    /// `edge0.weight` centred per column and transposed, `[inp][D]`, and `edge0.bias` centred:
    /// the fused edge kernel's form of the first layer (see `edge_centred`).
    pub w0t: Vec<f32>,
    pub b0c: Vec<f32>,
}

/// `A·B` of two row-major `D×D` matrices, accumulated in f64.
fn matmul_f64(a: &[f32], b: &[f32]) -> Vec<f64> {
    let mut c = vec![0.0f64; D * D];
    for i in 0..D {
        for k in 0..D {
            let aik = a[i * D + k] as f64;
            for j in 0..D {
                c[i * D + j] += aik * b[k * D + j] as f64;
            }
        }
    }
    c
}

impl EdgeBlock {
    /// The edge MLP `mlp_prefix` feeding Block `block_prefix`.
    pub fn load(w: &Weights, mlp_prefix: &str, block_prefix: &str) -> Result<Self, LoadError> {
        let mlp = Mlp::load(w, mlp_prefix)?;
        let k = Linear::load(w, &format!("{block_prefix}.attn.k"))?;
        let v = Linear::load(w, &format!("{block_prefix}.attn.v"))?;
        let mk = matmul_f64(&k.w, &mlp.l3.w);
        let mvf = matmul_f64(&v.w, &mlp.l3.w);
        let mut qk = vec![0.0f32; HEADS * D * HEAD_DIM];
        for h in 0..HEADS {
            for d in 0..D {
                for c in 0..HEAD_DIM {
                    qk[h * D * HEAD_DIM + d * HEAD_DIM + c] =
                        (0.25 * mk[(h * HEAD_DIM + c) * D + d]) as f32;
                }
            }
        }
        let mv = mvf.iter().map(|x| *x as f32).collect();
        let cv = (0..D)
            .map(|o| {
                let s: f64 = (0..D)
                    .map(|i| v.w[o * D + i] as f64 * mlp.l3.b[i] as f64)
                    .sum();
                (s + v.b[o] as f64) as f32
            })
            .collect();
        let inp = mlp.l0.inp;
        // W0 and b0 centred over the output dimension (in f64), W0 transposed.
        let w0 = &mlp.l0.w;
        let col_mean: Vec<f64> = (0..inp)
            .map(|j| (0..D).map(|d| w0[d * inp + j] as f64).sum::<f64>() / D as f64)
            .collect();
        let w0t = (0..inp * D)
            .map(|x| (w0[(x % D) * inp + x / D] as f64 - col_mean[x / D]) as f32)
            .collect();
        let b_mean = mlp.l0.b.iter().map(|b| *b as f64).sum::<f64>() / D as f64;
        let b0c = mlp
            .l0
            .b
            .iter()
            .map(|b| (*b as f64 - b_mean) as f32)
            .collect();
        Ok(Self {
            edge0: mlp.l0,
            edge_ln: mlp.ln,
            q: Linear::load(w, &format!("{block_prefix}.attn.q"))?,
            qk,
            mv,
            cv,
            tail: Tail::load(w, block_prefix)?,
            inp,
            w0t,
            b0c,
        })
    }

    /// `out = b0 + W0[:, var..]·g_const` (centred, see `edge_centred`), `var = inp − g_const.len()`:
    /// the constant part of an edge's first layer, for [`Edges::base`]. Scalar, fixed order.
    pub fn base_row(&self, g_const: &[f32], out: &mut [f32]) {
        let var = self.inp - g_const.len();
        for (d, o) in out[..D].iter_mut().enumerate() {
            let mut t = self.b0c[d];
            for (j, g) in g_const.iter().enumerate() {
                t += self.w0t[(var + j) * D + d] * *g;
            }
            *o = t;
        }
    }

    /// The base table for edges whose every column is per edge (`var = inp`): `b0` alone.
    pub fn bias_only(&self) -> &[f32] {
        &self.b0c
    }

    /// `x[m×D] ← Block(x, MLP(g), ·)` over compacted edges: query `r`'s keys are the valid edges
    /// `start[r] .. start[r + 1]` (masked edges are simply absent).
    ///
    /// Queries without a key get attention `o.bias` exactly (zero weights), so the q, q̃, value
    /// and `o` products run only on the queries that have keys.
    pub fn forward(&self, x: &mut [f32], m: usize, edges: &Edges, s: &mut Scratch) {
        let start = edges.start;
        if m == 0 {
            return;
        }
        let mut nq = 0;
        for r in 0..m {
            if start[r + 1] > start[r] {
                s.qrows[nq] = r;
                nq += 1;
            }
        }
        if nq > 0 {
            // Queries with keys (all of them in the common case: no copy).
            let dense = nq == m;
            if !dense {
                for (qi, &r) in s.qrows[..nq].iter().enumerate() {
                    s.xg[qi * D..(qi + 1) * D].copy_from_slice(&x[r * D..(r + 1) * D]);
                }
            }
            let xq: &[f32] = if dense { x } else { &s.xg };
            // q, then q̃_h per head.
            let t = crate::prof::span("edge: q, q~ gemm");
            self.q.forward(xq, D, &mut s.q, D, nq);
            for h in 0..HEADS {
                xwt(
                    &mut s.qt[h * D..],
                    HEADS * D,
                    &s.q[h * HEAD_DIM..],
                    D,
                    &self.qk[h * D * HEAD_DIM..(h + 1) * D * HEAD_DIM],
                    HEAD_DIM,
                    nq,
                    HEAD_DIM,
                    D,
                    false,
                );
            }
            drop(t);
            let t = crate::prof::span("edge: kernel");
            // Edge hidden r_j = ReLU(LN(W0 g_j + b0)), scores q̃_h·r_j, softmax,
            // r̄_h = Σ_j w_j r_j: one pass over the edges.
            let ln = &self.edge_ln;
            let p = EdgeParams {
                w0t: &self.w0t,
                g: &ln.g,
                b: &ln.b,
                edges,
            };
            edge_attention_any(
                &p,
                start,
                &s.qrows[..nq],
                &s.qt,
                &mut s.eh,
                &mut s.rbar,
                &mut s.wsum,
            );
            // Per edge: the first layer's `var` columns, LN (squares, scale, affine) + ReLU,
            // 4 head scores and 4 weighted sums of a HIDDEN row.
            let n_edges = start[m] as u64;
            crate::linalg::record_kernel(
                n_edges * (D as u64) * (2 * edges.var as u64 + 5 + 4 * HEADS as u64),
            );
            drop(t);
            let _t = crate::prof::span("edge: values, o gemm");
            // Values: att[:, h] = cv_h Σw + r̄_h·(Wv W3)_hᵀ.
            value_bias(&s.wsum, &self.cv, nq, &mut s.att);
            for h in 0..HEADS {
                xwt(
                    &mut s.att[h * HEAD_DIM..],
                    D,
                    &s.rbar[h * D..],
                    HEADS * D,
                    &self.mv[h * HEAD_DIM * D..],
                    D,
                    nq,
                    D,
                    HEAD_DIM,
                    true,
                );
            }
            if dense {
                self.tail.o.forward_raw(&s.att, D, &mut s.tmp, D, m);
            } else {
                self.tail.o.forward_raw(&s.att, D, &mut s.og, D, nq);
                s.tmp[..m * D].fill(0.0);
                for (qi, &r) in s.qrows[..nq].iter().enumerate() {
                    s.tmp[r * D..(r + 1) * D].copy_from_slice(&s.og[qi * D..(qi + 1) * D]);
                }
            }
        } else {
            s.tmp[..m * D].fill(0.0);
        }
        let _t = crate::prof::span("block tail: norm1, ffn, norm2");
        self.tail.after_o(x, &mut s.tmp, &mut s.hid, m);
    }
}

crate::simd_kernel! {
    /// Per query `r` and head: scores q_h·k_jh / 4 over its keys, masked softmax, weighted sum of
    /// v_jh into `att`. `kv` rows are `[k | v]`.
    fn block_attention<V>(q: &[f32], kv: &[f32], keys: Keys, mask: &[f32], m: usize, att: &mut [f32]) {
        let mut sc = [0.0f32; MAX_KEYS];
        let mut ok = [false; MAX_KEYS];
        for r in 0..m {
            let range = keys.range(r);
            let n = range.len();
            for (t, j) in range.clone().enumerate() {
                ok[t] = mask[j] != 0.0;
            }
            for h in 0..HEADS {
                let qh = &q[r * D + h * HEAD_DIM..r * D + (h + 1) * HEAD_DIM];
                for (t, j) in range.clone().enumerate() {
                    let kh = &kv[j * 2 * D + h * HEAD_DIM..j * 2 * D + (h + 1) * HEAD_DIM];
                    sc[t] = dot::<V>(qh, kh) / 4.0;
                }
                masked_softmax(&mut sc[..n], &ok[..n]);
                let out = &mut att[r * D + h * HEAD_DIM..r * D + (h + 1) * HEAD_DIM];
                out.fill(0.0);
                for (t, j) in range.clone().enumerate() {
                    if ok[t] {
                        let vh = &kv[j * 2 * D + D + h * HEAD_DIM..j * 2 * D + D + (h + 1) * HEAD_DIM];
                        axpy::<V>(out, sc[t], vh);
                    }
                }
            }
        }
    }
}

/// The edge MLP's first half, as the fused kernel reads it.
#[derive(Clone, Copy)]
struct EdgeParams<'a> {
    w0t: &'a [f32],
    g: &'a [f32],
    b: &'a [f32],
    edges: &'a Edges<'a>,
}

impl EdgeParams<'_> {
    /// The first layer's constant part of edge `e`: its row of `edges.base`.
    #[inline(always)]
    fn base(&self, e: usize) -> &[f32] {
        let i = self.edges.bidx.get(e).map_or(0, |&i| i as usize);
        &self.edges.base[i * D..(i + 1) * D]
    }
    /// The per-edge geometry of edge `e`.
    #[inline(always)]
    fn geom(&self, e: usize) -> &[f32] {
        let v = self.edges.var;
        &self.edges.geom[e * v..(e + 1) * v]
    }
}

/// The compacted edges of an [`EdgeBlock`] call.
///
/// An edge's geometry g splits into the columns that change from chunk to chunk (the first
/// `var`: positions, displacements) and constant ones (headings, sizes, attributes). The first
/// layer's constant part b0 + W0[:, var..]·g[var..] is computed once per decode by
/// [`EdgeBlock::base_row`] into a small table (`base`, one row per neighbour, obstacle or route
/// point) that edges index (`bidx`); per edge only the `var` columns are multiplied.
#[derive(Debug, Clone, Copy)]
pub struct Edges<'a> {
    /// `[edges × var]`, the per-edge columns.
    pub geom: &'a [f32],
    pub var: usize,
    /// Rows of `HIDDEN`: constant parts (`EdgeBlock::base_row`).
    pub base: &'a [f32],
    /// Row of `base` of each edge; empty: row 0 for every edge.
    pub bidx: &'a [u32],
    /// Query `r`'s edges are `start[r] .. start[r + 1]`.
    pub start: &'a [u32],
}

/// First half of one edge's hidden row: `t − mean(t)` for `t = b0 + Σ_j W0[:, j]·g_j`, computed
/// directly as `b0c + Σ_j W0c[:, j]·g_j` (input order) with the weights and bias centred at load
/// (the mean of a linear map is linear, so the LayerNorm's mean pass folds into the weights),
/// written to `out`; returns the squares' partial sums (the variance is their lane sum / D).
/// [`edge_finish`] normalises.
#[inline(always)]
fn edge_centred<V: V8>(p: &EdgeParams, e: usize, out: &mut [f32]) -> V {
    const NV: usize = D / 8;
    let mut v = [V::splat(0.0); NV];
    let base = p.base(e);
    for (i, vi) in v.iter_mut().enumerate() {
        *vi = V::load(&base[8 * i..]);
    }
    for (j, &gj) in p.geom(e).iter().enumerate() {
        let gv = V::splat(gj);
        let col = &p.w0t[j * D..(j + 1) * D];
        for (i, vi) in v.iter_mut().enumerate() {
            *vi = V::load(&col[8 * i..]).fma(gv, *vi);
        }
    }
    let mut even = v[0].mul(v[0]);
    let mut odd = v[1].mul(v[1]);
    for i in 1..NV / 2 {
        even = v[2 * i].fma(v[2 * i], even);
        odd = v[2 * i + 1].fma(v[2 * i + 1], odd);
    }
    for (i, vi) in v.iter().enumerate() {
        vi.store(&mut out[8 * i..]);
    }
    even.add(odd)
}

/// Second half: `row ← ReLU(row·rstd·γ + β)`.
#[inline(always)]
fn edge_finish<V: V8>(p: &EdgeParams, rstd: f32, row: &mut [f32]) {
    let (rv, zero) = (V::splat(rstd), V::splat(0.0));
    for i in 0..D / 8 {
        V::load(&row[8 * i..])
            .mul(rv)
            .fma(V::load(&p.g[8 * i..]), V::load(&p.b[8 * i..]))
            .max(zero)
            .store(&mut row[8 * i..]);
    }
}

crate::simd_kernel! {
    /// The re-associated attention core, fused with the edge MLP's first half: per query `qi`
    /// (row `qrows[qi]`, keys `start[row]..start[row + 1]`, at least one) the edge rows
    /// r_j = ReLU(LN(W0 g_j + b0)) (kept in `eh`), then per head h: scores q̃_h·r_j, softmax,
    /// r̄_h = Σ_j w_j r_j and Σ_j w_j.
    fn edge_attention<V>(p: &EdgeParams, start: &[u32], qrows: &[usize], qt: &[f32], eh: &mut [f32], rbar: &mut [f32], wsum: &mut [f32]) {
        let mut sc = [[0.0f32; MAX_KEYS]; HEADS];
        for (qi, &r) in qrows.iter().enumerate() {
            let (k0, k1) = (start[r] as usize, start[r + 1] as usize);
            let n = k1 - k0;
            let q = &qt[qi * HEADS * D..(qi + 1) * HEADS * D];
            // Edges in groups of 8: the group's lane sums, square roots and divisions are one
            // vector op each, and its scores come out as one vector per head.
            let mut t0 = 0;
            while t0 < n {
                let nb = (n - t0).min(8);
                let mut sq = [V::splat(0.0); 8];
                for (j, v) in sq.iter_mut().enumerate().take(nb) {
                    let e = k0 + t0 + j;
                    *v = edge_centred::<V>(p, e, &mut eh[e * D..(e + 1) * D]);
                }
                let var = V::hsum8(sq).div(V::splat(D as f32));
                let mut rstd = [0.0f32; 8];
                V::splat(1.0).div(var.add(V::splat(crate::layers::LN_EPS)).sqrt()).store(&mut rstd);
                let mut acc = [[V::splat(0.0); 8]; HEADS];
                for (j, &rs) in rstd.iter().enumerate().take(nb) {
                    let e = k0 + t0 + j;
                    let row = &mut eh[e * D..(e + 1) * D];
                    edge_finish::<V>(p, rs, row);
                    let a4 = dot4_acc::<V>(q, row);
                    for h in 0..HEADS {
                        acc[h][j] = a4[h];
                    }
                }
                for h in 0..HEADS {
                    V::hsum8(acc[h]).store(&mut sc[h][t0..]);
                }
                t0 += nb;
            }
            for h in 0..HEADS {
                wsum[qi * HEADS + h] = softmax::<V>(&mut sc[h], n);
            }
            // r̄_h accumulated in registers (8 blocks of 8), edges in order.
            for h in 0..HEADS {
                let mut acc = [V::splat(0.0); D / 8];
                for t in 0..n {
                    let w = V::splat(sc[h][t]);
                    let row = &eh[(k0 + t) * D..(k0 + t + 1) * D];
                    for (i, a) in acc.iter_mut().enumerate() {
                        *a = w.fma(V::load(&row[8 * i..]), *a);
                    }
                }
                let out = &mut rbar[(qi * HEADS + h) * D..(qi * HEADS + h + 1) * D];
                for (i, a) in acc.iter().enumerate() {
                    a.store(&mut out[8 * i..]);
                }
            }
        }
    }
}

/// [`edge_attention`] on 16-lane vectors (a `HIDDEN` row is 4 vectors): the same steps, half
/// the instructions. Scores, softmax and the variance's lane sums run on the 8-lane half type.
#[inline(always)]
fn edge_attention16<W: V16>(
    p: &EdgeParams,
    start: &[u32],
    qrows: &[usize],
    qt: &[f32],
    eh: &mut [f32],
    rbar: &mut [f32],
    wsum: &mut [f32],
) {
    type H<W> = <W as V16>::Half;
    const NV: usize = D / 16;
    let mut sc = [[0.0f32; MAX_KEYS]; HEADS];
    for (qi, &r) in qrows.iter().enumerate() {
        let (k0, k1) = (start[r] as usize, start[r + 1] as usize);
        let n = k1 - k0;
        let q = &qt[qi * HEADS * D..(qi + 1) * HEADS * D];
        let mut t0 = 0;
        while t0 < n {
            let nb = (n - t0).min(8);
            let mut sq = [H::<W>::splat(0.0); 8];
            for (j, sqj) in sq.iter_mut().enumerate().take(nb) {
                let e = k0 + t0 + j;
                let g = p.geom(e);
                let base = p.base(e);
                let mut v = [W::splat(0.0); NV];
                for (i, vi) in v.iter_mut().enumerate() {
                    *vi = W::load(&base[16 * i..]);
                }
                for (jj, &gj) in g.iter().enumerate() {
                    let gv = W::splat(gj);
                    let col = &p.w0t[jj * D..(jj + 1) * D];
                    for (i, vi) in v.iter_mut().enumerate() {
                        *vi = W::load(&col[16 * i..]).fma(gv, *vi);
                    }
                }
                let mut acc = v[0].mul(v[0]);
                for vi in &v[1..] {
                    acc = vi.fma(*vi, acc);
                }
                *sqj = acc.fold();
                let row = &mut eh[e * D..(e + 1) * D];
                for (i, vi) in v.iter().enumerate() {
                    vi.store(&mut row[16 * i..]);
                }
            }
            let var = H::<W>::hsum8(sq).div(H::<W>::splat(D as f32));
            let mut rstd = [0.0f32; 8];
            H::<W>::splat(1.0)
                .div(var.add(H::<W>::splat(crate::layers::LN_EPS)).sqrt())
                .store(&mut rstd);
            let mut acc = [[H::<W>::splat(0.0); 8]; HEADS];
            let zero = W::splat(0.0);
            for (j, &rs) in rstd.iter().enumerate().take(nb) {
                let e = k0 + t0 + j;
                let row = &mut eh[e * D..(e + 1) * D];
                let rv = W::splat(rs);
                let mut x = [W::splat(0.0); NV];
                for (i, xi) in x.iter_mut().enumerate() {
                    *xi = W::load(&row[16 * i..])
                        .mul(rv)
                        .fma(W::load(&p.g[16 * i..]), W::load(&p.b[16 * i..]))
                        .max(zero);
                    xi.store(&mut row[16 * i..]);
                }
                for h in 0..HEADS {
                    let mut a = W::load(&q[h * D..]).mul(x[0]);
                    for (i, xi) in x.iter().enumerate().skip(1) {
                        a = W::load(&q[h * D + 16 * i..]).fma(*xi, a);
                    }
                    acc[h][j] = a.fold();
                }
            }
            for h in 0..HEADS {
                H::<W>::hsum8(acc[h]).store(&mut sc[h][t0..]);
            }
            t0 += nb;
        }
        for h in 0..HEADS {
            wsum[qi * HEADS + h] = softmax::<H<W>>(&mut sc[h], n);
        }
        for h in 0..HEADS {
            let mut acc = [W::splat(0.0); NV];
            for t in 0..n {
                let w = W::splat(sc[h][t]);
                let row = &eh[(k0 + t) * D..(k0 + t + 1) * D];
                for (i, a) in acc.iter_mut().enumerate() {
                    *a = w.fma(W::load(&row[16 * i..]), *a);
                }
            }
            let out = &mut rbar[(qi * HEADS + h) * D..(qi * HEADS + h + 1) * D];
            for (i, a) in acc.iter().enumerate() {
                a.store(&mut out[16 * i..]);
            }
        }
    }
}

/// The edge kernel for this CPU: 16 lanes with AVX-512, else [`edge_attention`].
#[allow(clippy::too_many_arguments)]
fn edge_attention_any(
    p: &EdgeParams,
    start: &[u32],
    qrows: &[usize],
    qt: &[f32],
    eh: &mut [f32],
    rbar: &mut [f32],
    wsum: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    {
        /// # Safety
        /// Only on a CPU with AVX2, FMA, AVX-512F and AVX-512VL.
        #[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
        #[allow(clippy::too_many_arguments, unsafe_code)]
        unsafe fn wide(
            p: &EdgeParams,
            start: &[u32],
            qrows: &[usize],
            qt: &[f32],
            eh: &mut [f32],
            rbar: &mut [f32],
            wsum: &mut [f32],
        ) {
            crate::__avx2_type!();
            crate::__avx512_type!(Avx2);
            edge_attention16::<Avx512>(p, start, qrows, qt, eh, rbar, wsum)
        }
        if crate::simd::level() == crate::simd::Level::Avx512Vl {
            // SAFETY: `level()` detected the features `wide` is compiled for.
            #[allow(unsafe_code)]
            return unsafe { wide(p, start, qrows, qt, eh, rbar, wsum) };
        }
    }
    edge_attention(p, start, qrows, qt, eh, rbar, wsum)
}

crate::simd_kernel! {
    /// `att[r, h·16..] = cv_h · wsum[r, h]`: the value bias of the re-associated form.
    fn value_bias<V>(wsum: &[f32], cv: &[f32], m: usize, att: &mut [f32]) {
        for r in 0..m {
            for h in 0..HEADS {
                let w = V::splat(wsum[r * HEADS + h]);
                for i in 0..HEAD_DIM / 8 {
                    let o = r * D + h * HEAD_DIM + 8 * i;
                    V::load(&cv[h * HEAD_DIM + 8 * i..]).mul(w).store(&mut att[o..]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::weights::SplitMix;

    fn rand_vec(rng: &mut SplitMix, n: usize, a: f32) -> Vec<f32> {
        (0..n).map(|_| rng.uniform(-a, a)).collect()
    }

    /// Attention by the definition, in f64, one query: scores, −1e9 fill, softmax · mask.
    fn reference_attention(q: &[f32], k: &[Vec<f32>], v: &[Vec<f32>], mask: &[f32]) -> Vec<f64> {
        let mut out = vec![0.0f64; D];
        for h in 0..HEADS {
            let r = h * HEAD_DIM..(h + 1) * HEAD_DIM;
            let s: Vec<f64> = k
                .iter()
                .zip(mask)
                .map(|(k, m)| {
                    if *m == 0.0 {
                        -1e9
                    } else {
                        r.clone().map(|i| q[i] as f64 * k[i] as f64).sum::<f64>() / 4.0
                    }
                })
                .collect();
            let mx = s.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let ex: Vec<f64> = s.iter().map(|x| (x - mx).exp()).collect();
            let tot: f64 = ex.iter().sum();
            for (j, e) in ex.iter().enumerate() {
                let w = e / tot * mask[j] as f64;
                for i in r.clone() {
                    out[i] += w * v[j][i] as f64;
                }
            }
        }
        out
    }

    #[test]
    fn block_attention_matches_definition() {
        let w = Weights::random(11);
        let b = Block::load(&w, "bb.global").unwrap();
        let mut rng = SplitMix(5);
        let n = 7;
        let e = rand_vec(&mut rng, n * D, 1.0);
        let x0 = rand_vec(&mut rng, 2 * D, 1.0);
        let mask = [1.0, 0.0, 1.0, 1.0, 0.0, 1.0, 1.0];
        let mut s = Scratch::new(2, n);
        let mut x = x0.clone();
        b.forward(&mut x, 2, &e, Keys::Shared(n), &mask, &mut s);
        // Check the pre-`o` attention of query 1 against the definition.
        let lin = |l: &Linear, x: &[f32]| -> Vec<f32> {
            (0..l.out)
                .map(|o| {
                    (0..l.inp)
                        .map(|i| l.w[o * l.inp + i] as f64 * x[i] as f64)
                        .sum::<f64>() as f32
                        + l.b[o]
                })
                .collect()
        };
        let q = lin(&b.q, &x0[D..]);
        let kv: Vec<Vec<f32>> = (0..n).map(|j| lin(&b.kv, &e[j * D..(j + 1) * D])).collect();
        let k: Vec<Vec<f32>> = kv.iter().map(|r| r[..D].to_vec()).collect();
        let v: Vec<Vec<f32>> = kv.iter().map(|r| r[D..].to_vec()).collect();
        let want = reference_attention(&q, &k, &v, &mask);
        for i in 0..D {
            assert!(
                (s.att[D + i] as f64 - want[i]).abs() < 1e-5,
                "{i}: {} vs {}",
                s.att[D + i],
                want[i]
            );
        }
    }

    #[test]
    fn no_valid_key_gives_o_bias() {
        let w = Weights::random(2);
        let b = Block::load(&w, "bb.aa").unwrap();
        let mut s = Scratch::new(1, 4);
        let mut x = vec![0.3f32; D];
        let e = vec![1.0f32; 4 * D];
        b.forward(&mut x, 1, &e, Keys::Grouped(4), &[0.0; 4], &mut s);
        assert!(s.att.iter().take(D).all(|v| *v == 0.0));
    }

    /// The re-associated EdgeBlock equals edge MLP + Block within float noise.
    #[test]
    fn edge_block_equals_mlp_then_block() {
        let w = Weights::random(7);
        let eb = EdgeBlock::load(&w, "dec.int_edge", "dec.int").unwrap();
        let mlp = Mlp::load(&w, "dec.int_edge").unwrap();
        let blk = Block::load(&w, "dec.int").unwrap();
        let mut rng = SplitMix(9);
        let (m, e) = (5, 8);
        let geom = rand_vec(&mut rng, m * e * 6, 3.0);
        let mut mask = vec![1.0f32; m * e];
        for (i, v) in mask.iter_mut().enumerate() {
            if i % 3 == 1 {
                *v = 0.0;
            }
        }
        mask[4 * e..5 * e].fill(0.0); // query 4: no valid key
        let x0 = rand_vec(&mut rng, m * D, 1.0);
        let mut s = Scratch::new(m, m * e);
        // Compact the valid edges.
        let mut cgeom = Vec::new();
        let mut start = vec![0u32];
        for r in 0..m {
            for t in 0..e {
                if mask[r * e + t] != 0.0 {
                    cgeom.extend_from_slice(&geom[(r * e + t) * 6..(r * e + t + 1) * 6]);
                }
            }
            start.push((cgeom.len() / 6) as u32);
        }
        let mut a = x0.clone();
        let edges = Edges {
            geom: &cgeom,
            var: 6,
            base: eb.bias_only(),
            bidx: &[],
            start: &start,
        };
        eb.forward(&mut a, m, &edges, &mut s);
        // The same with the last two columns folded into per-edge base rows.
        let n = cgeom.len() / 6;
        let mut vgeom = Vec::new();
        let mut base = vec![0.0f32; n * D];
        for e in 0..n {
            vgeom.extend_from_slice(&cgeom[e * 6..e * 6 + 4]);
            eb.base_row(&cgeom[e * 6 + 4..e * 6 + 6], &mut base[e * D..(e + 1) * D]);
        }
        let bidx: Vec<u32> = (0..n as u32).collect();
        let mut a2 = x0.clone();
        eb.forward(
            &mut a2,
            m,
            &Edges {
                geom: &vgeom,
                var: 4,
                base: &base,
                bidx: &bidx,
                start: &start,
            },
            &mut s,
        );
        let err2 = a
            .iter()
            .zip(&a2)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(err2 < 1e-5, "split base {err2}");
        let mut hid = vec![0.0; m * e * D];
        let mut edges = vec![0.0; m * e * D];
        mlp.forward(&geom, 6, &mut hid, &mut edges, m * e);
        let mut b = x0.clone();
        blk.forward(&mut b, m, &edges, Keys::Grouped(e), &mask, &mut s);
        let err = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(err < 2e-5, "max abs difference {err}");
    }

    #[test]
    fn softmax_masks() {
        let mut s = [1.0, 2.0, 3.0];
        let t = masked_softmax(&mut s, &[true, false, true]);
        assert_eq!(s[1], 0.0);
        assert!((s[0] + s[2] - 1.0).abs() < 1e-6 && (t - 1.0).abs() < 1e-6);
        assert!((s[2] / s[0] - std::f32::consts::E.powi(2)).abs() < 1e-4);
        let mut z = [5.0, 6.0];
        assert_eq!(masked_softmax(&mut z, &[false, false]), 0.0);
        assert_eq!(z, [0.0, 0.0]);
    }
}
