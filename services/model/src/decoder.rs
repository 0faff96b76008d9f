//! The interactive autoregressive decoder (`dec.`, `MODEL.md`): 16 chunks of 5 steps, every row
//! (agent, mode) re-expressing its neighbours' decoded positions in its own frame.
//!
//! Rows are `a·K + k` over the active agents `a` (the ego is `a = 0`), so the ego's `K` rows
//! come first and every parameter set (shared interaction, ego, SV) runs on one contiguous
//! range of rows: one GEMM per layer and range.
//!
//! - **MPP**: every row decoded; row (i, k) interacts with mode k of its neighbours.
//! - **CMP**: the ego's ŷ, δ follow the given rollout; the ego rows are not computed at all
//!   (its hidden state reaches no other row — interaction edges carry geometry only), so the SVs'
//!   chunk c sees the ego up to step 5c only: temporally causal by construction.

// Unsafe only where allowed explicitly (`simd_kernel!` expansions, documented).
#![deny(unsafe_code)]

use glam::Vec2;
use vigil_interfaces::*;

use crate::attention::{EdgeBlock, Edges};
use crate::geometry::{Agents, index, rot, rot_t};
use crate::layers::{LayerNorm, Mlp, TwoLayer};
use crate::model::Decoded;
use crate::simd::{V8, exp8};
use crate::weights::{Decode, LoadError, Weights};
use crate::workspace::Workspace;

const D: usize = HIDDEN;
const K: usize = MODES;
const S: usize = CHUNK;
/// Per-edge (chunk-dependent) geometry columns: interaction [δ_ij, ŷ_ij − ŷ_i], obstacle and
/// route [relative position]; the rest of each edge's input is constant over the decode.
pub const INT_VAR: usize = 4;
pub const OBS_VAR: usize = 2;
pub const ROUTE_VAR: usize = 2;
/// Fusion input width `[h, n, ŷ/10]`.
pub const FUSE_IN: usize = 2 * D + 2;
/// Most rows (agents × modes).
pub const MAX_ROWS: usize = MODEL_AGENTS * K;
/// Most edges of one Block call (the interaction's rows × neighbours).
pub const MAX_EDGES: usize = MAX_ROWS * K_AA;
const _: () = assert!(MAX_EDGES >= K * MODEL_ROUTE && MAX_EDGES >= MAX_ROWS * K_OBS);

/// The decoder's parameters (ego and SV sets, the shared interaction).
#[derive(Debug, Clone)]
pub struct Decoder {
    pub int: EdgeBlock,
    pub sv_obs: EdgeBlock,
    pub ego_obs: EdgeBlock,
    pub ego_route: EdgeBlock,
    pub ego: Side,
    pub sv: Side,
    /// Chunks with decoded SV rows (`model.json` `sv_chunks`).
    pub sv_chunks: usize,
    /// The decoded SV set (`model.json` `decode`).
    pub decode: Decode,
    /// Entries of the ego's neighbour list decoded (`model.json` `decode_neighbours`).
    pub decode_neighbours: usize,
}

/// The parameters not shared between ego and SVs, after local fusion.
#[derive(Debug, Clone)]
pub struct Side {
    pub fuse: Mlp,
    /// Columns `2D` and `2D + 1` of `fuse.0.weight` (the weights of ŷ/10), contiguous.
    pub fuse_wy: [Vec<f32>; 2],
    pub fuse_norm: LayerNorm,
    pub head: TwoLayer,
    pub conf: TwoLayer,
}

impl Side {
    fn load(w: &Weights, who: &str) -> Result<Self, LoadError> {
        let fuse = Mlp::load(w, &format!("dec.{who}_fuse"))?;
        let col = |c: usize| {
            (0..D)
                .map(|o| fuse.l0.w[o * FUSE_IN + c])
                .collect::<Vec<f32>>()
        };
        let fuse_wy = [col(2 * D), col(2 * D + 1)];
        Ok(Self {
            fuse,
            fuse_wy,
            fuse_norm: LayerNorm::load(w, &format!("dec.{who}_fuse_norm"))?,
            head: TwoLayer::load(w, &format!("dec.{who}_head"))?,
            conf: TwoLayer::load(w, &format!("dec.{who}_conf"))?,
        })
    }
}

/// Buffers of the decoder.
#[derive(Debug)]
pub struct Scratch {
    h: Vec<f32>,
    yhat: Vec<Vec2>,
    delta: Vec<Vec2>,
    /// ŷ of each row when its decoding stopped (0 for rows never decoded).
    y_stop: Vec<Vec2>,
    /// Scene position R ŷ + p and scene displacement R δ of every row.
    w: Vec<Vec2>,
    dsc: Vec<Vec2>,
    /// Compacted edge geometry of the Block being built and its per-query offsets.
    geom: Vec<f32>,
    start: Vec<u32>,
    /// Per agent: the fusion's constant part `W[:, D..2D]·n + b`.
    fuse_n: Vec<f32>,
    f0: Vec<f32>,
    f1: Vec<f32>,
    hid: Vec<f32>,
    out: Vec<f32>,
    logit: Vec<f32>,
    /// Per (agent, neighbour): active index (−1 none).
    nb: Vec<i32>,
    /// Per (agent, obstacle): index (−1 none) and position.
    ob: Vec<i32>,
    ob_xy: Vec<Vec2>,
    /// Constant parts of the edges' first layers (`Edges::base`): per (agent, neighbour) from the
    /// heading difference, per (agent, obstacle) from its heading and size, per route point from
    /// its direction and attributes.
    int_base: Vec<f32>,
    obs_base: Vec<f32>,
    route_base: Vec<f32>,
    /// Base row of each edge of the Block being built.
    bidx: Vec<u32>,
}

impl Default for Scratch {
    fn default() -> Self {
        let n = MODEL_AGENTS;
        Self {
            h: vec![0.0; MAX_ROWS * D],
            yhat: vec![Vec2::ZERO; MAX_ROWS],
            delta: vec![Vec2::ZERO; MAX_ROWS],
            y_stop: vec![Vec2::ZERO; MAX_ROWS],
            w: vec![Vec2::ZERO; MAX_ROWS],
            dsc: vec![Vec2::ZERO; MAX_ROWS],
            geom: vec![0.0; MAX_EDGES * INT_VAR],
            start: vec![0; MAX_ROWS + 1],
            fuse_n: vec![0.0; n * D],
            f0: vec![0.0; MAX_ROWS * D],
            f1: vec![0.0; MAX_ROWS * D],
            hid: vec![0.0; MAX_ROWS * D],
            out: vec![0.0; MAX_ROWS * 4 * S],
            logit: vec![0.0; MAX_ROWS],
            nb: vec![-1; n * K_AA],
            ob: vec![-1; n * K_OBS],
            ob_xy: vec![Vec2::ZERO; n * K_OBS],
            int_base: vec![0.0; n * K_AA * D],
            obs_base: vec![0.0; n * K_OBS * D],
            route_base: vec![0.0; MODEL_ROUTE * D],
            bidx: vec![0; MAX_EDGES],
        }
    }
}

/// ELU(x) + 1 + 1e-3 (α = 1) on 8 lanes.
#[inline(always)]
fn scale8<V: V8>(x: V) -> V {
    let zero = V::splat(0.0);
    let neg = exp8(x.min(zero)).sub(V::splat(1.0));
    // x > 0 ? x : eˣ − 1, then + 1 + 1e-3 (in that order, as PyTorch).
    zero.select_lt(x, x, neg)
        .add(V::splat(1.0))
        .add(V::splat(1e-3))
}

impl Decoder {
    pub fn load(w: &Weights) -> Result<Self, LoadError> {
        Ok(Self {
            int: EdgeBlock::load(w, "dec.int_edge", "dec.int")?,
            sv_obs: EdgeBlock::load(w, "dec.sv_obs_edge", "dec.sv_obs")?,
            ego_obs: EdgeBlock::load(w, "dec.ego_obs_edge", "dec.ego_obs")?,
            ego_route: EdgeBlock::load(w, "dec.ego_route_edge", "dec.ego_route")?,
            ego: Side::load(w, "ego")?,
            sv: Side::load(w, "sv")?,
            sv_chunks: w.config.sv_chunks,
            decode: w.config.decode,
            decode_neighbours: w.config.decode_neighbours,
        })
    }

    /// The SV slots this model decodes (`MODEL.md` "v2", `decode`): every slot, or the slots of
    /// the first `decode_neighbours` entries of the ego's ranked neighbour list `aa_index[0]`.
    pub fn decoded_slots(&self, input: &ModelInput) -> [bool; MODEL_AGENTS] {
        match self.decode {
            Decode::All => [true; MODEL_AGENTS],
            Decode::EgoNeighbours => {
                let mut d = [false; MODEL_AGENTS];
                for &j in input.aa_index[0].iter().take(self.decode_neighbours) {
                    if let Some(j) = index(j, MODEL_AGENTS).filter(|&j| j != 0) {
                        d[j] = true;
                    }
                }
                d
            }
        }
    }

    /// Decode every active agent: MPP when `rollout` is `None`, CMP with the ego fixed to it.
    /// SV rows are decoded for chunks `0 .. min(sv_chunks, chunk_limit)` (`chunk_limit` =
    /// `CHUNKS` for the full pass); later steps follow the SV's last decoded chunk displacement.
    pub fn forward(
        &self,
        input: &ModelInput,
        features: &[f32; SNAPSHOT_FEATURES],
        rollout: Option<&[[f32; 2]; HORIZON]>,
        chunk_limit: usize,
        ws: &mut Workspace,
        out: &mut Decoded,
    ) {
        // Active agents: the ego, the decoded SVs, then the SVs held at constant velocity.
        let (ag, n_dec) = Agents::build_ordered(input, &self.decoded_slots(input));
        ws.agents = ag;
        let n = ag.n;
        let rows = n * K;
        let rows_dec = n_dec * K;
        let d = &mut ws.dec;
        // The ego is active index 0; in CMP its rows are state only.
        let r0 = if rollout.is_some() { K } else { 0 };
        // Chunks with decoded SV rows, and chunks run (CMP stops with the SVs).
        let l = if n_dec > 1 {
            self.sv_chunks.min(chunk_limit)
        } else {
            0
        };
        let n_chunks = if rollout.is_some() { l } else { CHUNKS };

        self.prepare(input, features, &ag, n_dec, d);
        if let Some(y) = rollout {
            for k in 0..K {
                out.loc[0][k] = *y;
                out.scale[0][k] = [[1.0, 1.0]; HORIZON];
            }
        }

        for c in 0..n_chunks {
            let sv_live = c < l;
            // Rows decoded at this chunk: [r0, q_end).
            let q_end = if sv_live { rows_dec } else { K };
            // Scene position and displacement of every row (the ego's too: SVs read it).
            for a in 0..n {
                for k in 0..K {
                    let r = a * K + k;
                    d.w[r] = rot(ag.c[a], ag.s[a], d.yhat[r]) + ag.p[a];
                    d.dsc[r] = rot(ag.c[a], ag.s[a], d.delta[r]);
                }
            }

            // 1. Interaction (shared parameters), valid edges only.
            let t = crate::prof::span("dec: geometry");
            let mut ne = 0;
            d.start[0] = 0;
            for r in r0..q_end {
                let a = r / K;
                let k = r % K;
                let (ca, sa, pa, y) = (ag.c[a], ag.s[a], ag.p[a], d.yhat[r]);
                for m in 0..K_AA {
                    let j = d.nb[a * K_AA + m];
                    if j < 0 {
                        continue;
                    }
                    let rj = j as usize * K + k;
                    let yij = rot_t(ca, sa, d.w[rj] - pa);
                    let dij = rot_t(ca, sa, d.dsc[rj]);
                    let rel = yij - y;
                    d.geom[ne * INT_VAR..(ne + 1) * INT_VAR]
                        .copy_from_slice(&[dij.x, dij.y, rel.x, rel.y]);
                    d.bidx[ne] = (a * K_AA + m) as u32;
                    ne += 1;
                }
                d.start[r - r0 + 1] = ne as u32;
            }
            drop(t);
            let edges = Edges {
                geom: &d.geom,
                var: INT_VAR,
                base: &d.int_base,
                bidx: &d.bidx,
                start: &d.start,
            };
            self.int
                .forward(&mut d.h[r0 * D..q_end * D], q_end - r0, &edges, &mut ws.att);

            // 2. Local fusion: obstacles (ego rows with the ego's parameters, then SV rows), then
            // the ego's route.
            if r0 == 0 {
                self.obstacle_edges(d, &ag, 0, K);
                let edges = Edges {
                    geom: &d.geom,
                    var: OBS_VAR,
                    base: &d.obs_base,
                    bidx: &d.bidx,
                    start: &d.start,
                };
                self.ego_obs
                    .forward(&mut d.h[..K * D], K, &edges, &mut ws.att);
            }
            if sv_live {
                self.obstacle_edges(d, &ag, K, rows_dec);
                let edges = Edges {
                    geom: &d.geom,
                    var: OBS_VAR,
                    base: &d.obs_base,
                    bidx: &d.bidx,
                    start: &d.start,
                };
                self.sv_obs.forward(
                    &mut d.h[K * D..rows_dec * D],
                    rows_dec - K,
                    &edges,
                    &mut ws.att,
                );
            }
            if r0 == 0 {
                let (c0, s0) = (ag.c[0], ag.s[0]);
                let mut ne = 0;
                d.start[0] = 0;
                for k in 0..K {
                    let w0 = d.w[k];
                    for q in 0..MODEL_ROUTE {
                        if input.route_mask[q] == 0.0 {
                            continue;
                        }
                        let rel = rot_t(c0, s0, Vec2::from(input.route_xy[q]) - w0);
                        d.geom[ne * ROUTE_VAR..(ne + 1) * ROUTE_VAR]
                            .copy_from_slice(&[rel.x, rel.y]);
                        d.bidx[ne] = q as u32;
                        ne += 1;
                    }
                    d.start[k + 1] = ne as u32;
                }
                let edges = Edges {
                    geom: &d.geom,
                    var: ROUTE_VAR,
                    base: &d.route_base,
                    bidx: &d.bidx,
                    start: &d.start,
                };
                self.ego_route
                    .forward(&mut d.h[..K * D], K, &edges, &mut ws.att);
            }

            // 3. Fusion and 4. head, per parameter set.
            let _t = crate::prof::span("dec: fusion, head");
            if r0 == 0 {
                self.fuse_and_head(&self.ego, d, 0, K, c, out, &ag);
            }
            if sv_live {
                self.fuse_and_head(&self.sv, d, K, rows_dec, c, out, &ag);
                if c + 1 == l {
                    d.y_stop[K..rows_dec].copy_from_slice(&d.yhat[K..rows_dec]);
                }
            }
            if let Some(y) = rollout {
                // The ego follows the rollout: ŷ, δ as if it had been decoded.
                let last = Vec2::from(y[c * S + S - 1]);
                for k in 0..K {
                    d.delta[k] = last - d.yhat[k];
                    d.yhat[k] = last;
                }
            }
            // Rows not decoded: constant velocity from where decoding stopped,
            // ŷ = ŷ_stop + (c + 1 − stop)·δ (δ unchanged).
            if !sv_live {
                let u = (c + 1 - l) as f32;
                for r in K..rows_dec {
                    d.yhat[r] = d.y_stop[r] + d.delta[r] * u;
                }
            }
            let u = (c + 1) as f32;
            for r in rows_dec..rows {
                d.yhat[r] = d.delta[r] * u;
            }
        }

        // SV steps after the decoded ones: the line of the last decoded chunk, δ/5 per step,
        // at the last decoded scale; SVs held at constant velocity: their line from t = 0.
        let t0 = S * l;
        for r in K..rows_dec {
            let (i, k) = (ag.slot[r / K], r % K);
            let sc = if t0 > 0 {
                out.scale[i][k][t0 - 1]
            } else {
                [1.0, 1.0]
            };
            for t in t0..HORIZON {
                let u = (t + 1 - t0) as f32 / S as f32;
                out.loc[i][k][t] = (d.y_stop[r] + d.delta[r] * u).into();
                out.scale[i][k][t] = sc;
            }
        }
        for r in rows_dec..rows {
            let (i, k) = (ag.slot[r / K], r % K);
            for t in 0..HORIZON {
                let u = (t + 1) as f32 / S as f32;
                out.loc[i][k][t] = (d.delta[r] * u).into();
                out.scale[i][k][t] = [1.0, 1.0];
            }
        }

        // Confidences.
        if r0 == 0 {
            self.ego
                .conf
                .forward(&d.h[..K * D], &mut d.hid, &mut d.logit, 1, K);
        } else {
            d.logit[..K].fill(0.0);
        }
        self.sv.conf.forward(
            &d.h[K * D..rows_dec * D],
            &mut d.hid,
            &mut d.logit[K..],
            1,
            rows_dec - K,
        );
        d.logit[rows_dec..rows].fill(0.0);
        for a in 0..n {
            let i = ag.slot[a];
            let l = &d.logit[a * K..(a + 1) * K];
            out.logits[i].copy_from_slice(l);
            let mx = l.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
            let mut tot = 0.0f32;
            for k in 0..K {
                out.confidence[i][k] = (l[k] - mx).exp();
                tot += out.confidence[i][k];
            }
            for k in 0..K {
                out.confidence[i][k] /= tot;
            }
        }
    }

    /// Valid obstacle edges of rows `lo..hi` into `geom` / `start` (relative to `lo`).
    fn obstacle_edges(&self, d: &mut Scratch, ag: &Agents, lo: usize, hi: usize) {
        let mut ne = 0;
        d.start[0] = 0;
        for r in lo..hi {
            let a = r / K;
            let (ca, sa, wr) = (ag.c[a], ag.s[a], d.w[r]);
            for o in 0..K_OBS {
                if d.ob[a * K_OBS + o] < 0 {
                    continue;
                }
                let rel = rot_t(ca, sa, d.ob_xy[a * K_OBS + o] - wr);
                d.geom[ne * OBS_VAR..(ne + 1) * OBS_VAR].copy_from_slice(&[rel.x, rel.y]);
                d.bidx[ne] = (a * K_OBS + o) as u32;
                ne += 1;
            }
            d.start[r - lo + 1] = ne as u32;
        }
    }

    /// Per-call constants: initial state, neighbourhood tables, the fusion's `n` part.
    /// Agents `n_dec..` are held at constant velocity: state only.
    fn prepare(
        &self,
        input: &ModelInput,
        features: &[f32; SNAPSHOT_FEATURES],
        ag: &Agents,
        n_dec: usize,
        d: &mut Scratch,
    ) {
        for a in 0..ag.n {
            let d0 = rot_t(ag.c[a], ag.s[a], ag.d[a]) * S as f32;
            for k in 0..K {
                d.yhat[a * K + k] = Vec2::ZERO;
                d.y_stop[a * K + k] = Vec2::ZERO;
                d.delta[a * K + k] = d0;
            }
        }
        for a in 0..n_dec {
            let i = ag.slot[a];
            let base = i * (K + 1) * D;
            d.h[a * K * D..(a + 1) * K * D]
                .copy_from_slice(&features[base + D..base + (K + 1) * D]);
            for m in 0..K_AA {
                let j = ag.neighbour(input.aa_index[i][m]);
                d.nb[a * K_AA + m] = j.map_or(-1, |j| j as i32);
                if let Some(j) = j {
                    let dyaw = ag.yaw[j] - ag.yaw[a];
                    let e = a * K_AA + m;
                    self.int.base_row(
                        &[dyaw.cos(), dyaw.sin()],
                        &mut d.int_base[e * D..(e + 1) * D],
                    );
                }
            }
            for o in 0..K_OBS {
                let e = a * K_OBS + o;
                match index(input.obs_index[i][o], MODEL_OBSTACLES) {
                    Some(j) => {
                        d.ob[e] = j as i32;
                        d.ob_xy[e] = Vec2::from(input.obs_xy[j]);
                        let dyaw = input.obs_yaw[j] - ag.yaw[a];
                        let sz = input.obs_size[j];
                        let blk = if a == 0 { &self.ego_obs } else { &self.sv_obs };
                        blk.base_row(
                            &[dyaw.cos(), dyaw.sin(), sz[0], sz[1]],
                            &mut d.obs_base[e * D..(e + 1) * D],
                        );
                    }
                    None => d.ob[e] = -1,
                }
            }
            // Fusion constant: W[:, D..2D]·n_a + b.
            let side = if a == 0 { &self.ego } else { &self.sv };
            let l0 = &side.fuse.l0;
            d.fuse_n[a * D..(a + 1) * D].copy_from_slice(&l0.b);
            l0.forward_cols(
                &features[base..base + D],
                D,
                D..2 * D,
                &mut d.fuse_n[a * D..],
                D,
                1,
                true,
            );
        }
        let (c0, s0) = (ag.c[0], ag.s[0]);
        for q in 0..MODEL_ROUTE {
            let dir = rot_t(c0, s0, Vec2::from(input.route_dir[q]));
            let mut st = [0.0f32; 2 + ROUTE_ATTR];
            st[0] = dir.x;
            st[1] = dir.y;
            st[2..].copy_from_slice(&input.route_attr[q]);
            if input.route_mask[q] != 0.0 {
                self.ego_route
                    .base_row(&st, &mut d.route_base[q * D..(q + 1) * D]);
            }
        }
    }

    /// Fusion, head and state update of rows `lo..hi` with parameter set `side`, chunk `c`.
    #[allow(clippy::too_many_arguments)]
    fn fuse_and_head(
        &self,
        side: &Side,
        d: &mut Scratch,
        lo: usize,
        hi: usize,
        c: usize,
        out: &mut Decoded,
        ag: &Agents,
    ) {
        let m = hi - lo;
        if m == 0 {
            return;
        }
        // f0 = W[:, 0..D]·h + (W[:, D..2D]·n + b) + W[:, 2D..]·ŷ/10, then LN, ReLU.
        let l0 = &side.fuse.l0;
        fuse_init(
            &mut d.f0,
            &d.fuse_n,
            &d.yhat,
            &side.fuse_wy[0],
            &side.fuse_wy[1],
            lo,
            hi,
        );
        l0.forward_cols(&d.h[lo * D..hi * D], D, 0..D, &mut d.f0, D, m, true);
        side.fuse.ln.apply(&mut d.f0, D, m, true);
        side.fuse.l3.forward_raw(&d.f0, D, &mut d.f1, D, m);
        side.fuse_norm
            .residual(&mut d.h[lo * D..hi * D], &d.f1, Some(&side.fuse.l3.b), m);
        // Head: o [S][4] per row.
        side.head
            .forward(&d.h[lo * D..hi * D], &mut d.hid, &mut d.out, 4 * S, m);
        head_update(&d.out, lo, hi, c, &ag.slot, &mut d.yhat, &mut d.delta, out);
    }
}

crate::simd_kernel! {
    /// Head outputs `o` of rows `lo..hi` → loc (ŷ + cumulative Δ), scale, and the new ŷ, δ.
    fn head_update<V>(o: &[f32], lo: usize, hi: usize, c: usize, slot: &[usize; MODEL_AGENTS], yhat: &mut [Vec2], delta: &mut [Vec2], out: &mut Decoded) {
        let mut raw = [0.0f32; 16];
        for r in lo..hi {
            let (a, k) = (r / K, r % K);
            let i = slot[a];
            let row = &o[(r - lo) * 4 * S..(r - lo + 1) * 4 * S];
            for s in 0..S {
                raw[2 * s] = row[4 * s + 2];
                raw[2 * s + 1] = row[4 * s + 3];
            }
            scale8(V::load(&raw)).store(&mut raw);
            scale8(V::load(&raw[8..])).store(&mut raw[8..]);
            let mut cum = Vec2::ZERO;
            let mut loc = yhat[r];
            for s in 0..S {
                cum += Vec2::new(row[4 * s], row[4 * s + 1]);
                loc = yhat[r] + cum;
                out.loc[i][k][c * S + s] = loc.into();
                out.scale[i][k][c * S + s] = [raw[2 * s], raw[2 * s + 1]];
            }
            delta[r] = loc - yhat[r];
            yhat[r] = loc;
        }
    }
}

crate::simd_kernel! {
    /// `f0[r] = (W_n·n_a + b) + w_x·ŷx/10 + w_y·ŷy/10` for rows `lo..hi`: the fusion's first
    /// layer without its `h` part (added by a GEMM after).
    fn fuse_init<V>(f0: &mut [f32], fuse_n: &[f32], yhat: &[Vec2], wx: &[f32], wy: &[f32], lo: usize, hi: usize) {
        for r in lo..hi {
            let a = r / K;
            let y = yhat[r] / 10.0;
            let (yx, yy) = (V::splat(y.x), V::splat(y.y));
            for i in 0..D / 8 {
                let t = V::load(&wx[8 * i..]).mul(yx).add(V::load(&wy[8 * i..]).mul(yy));
                V::load(&fuse_n[a * D + 8 * i..]).add(t).store(&mut f0[(r - lo) * D + 8 * i..]);
            }
        }
    }
}
