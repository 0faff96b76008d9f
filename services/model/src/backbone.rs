//! The backbone (`bb.`, `MODEL.md` steps 1–6): node tokens → temporal Block → agent–agent →
//! lane–agent → global → multimodal projection. Run once per tick by the encoder; its output is
//! the snapshot's `features` `[agent][1 + MODES][HIDDEN]`.
//!
//! All active agents are processed together: the token MLP runs on one `agents × history` matrix,
//! each Block on `agents` queries with their grouped neighbourhoods as key rows.

#![forbid(unsafe_code)]

use glam::Vec2;
use vigil_interfaces::*;

use crate::attention::{Block, EdgeBlock, Edges, Keys};
use crate::geometry::{Agents, index, rot_t};
use crate::layers::{LayerNorm, Linear, Mlp};
use crate::weights::{LoadError, Weights};
use crate::workspace::Workspace;

const D: usize = HIDDEN;
const H: usize = HISTORY;
/// Node token width: relative position, displacement, attributes.
pub const TOKEN: usize = 2 + 2 + AGENT_ATTR;
/// Agent–agent edge geometry width.
pub const AA_GEOM: usize = 6;
/// Lane–agent edge geometry width.
pub const LA_GEOM: usize = 2 + 2 + LANE_ATTR;

/// The backbone's parameters.
#[derive(Debug, Clone)]
pub struct Backbone {
    pub node_emb: Mlp,
    pub pos_emb: Vec<f32>,
    pub temporal: Block,
    pub aa_edge: Mlp,
    pub aa_nbr: Linear,
    pub aa: Block,
    /// `bb.la_edge` + `bb.la` (keys are pure edge-MLP outputs, so the re-associated form).
    pub la: EdgeBlock,
    pub global: Block,
    pub modes: Linear,
    pub modes_norm: LayerNorm,
}

impl Backbone {
    pub fn load(w: &Weights) -> Result<Self, LoadError> {
        Ok(Self {
            node_emb: Mlp::load(w, "bb.node_emb")?,
            pos_emb: w.get("bb.pos_emb")?.to_vec(),
            temporal: Block::load(w, "bb.temporal")?,
            aa_edge: Mlp::load(w, "bb.aa_edge")?,
            aa_nbr: Linear::load(w, "bb.aa_nbr")?,
            aa: Block::load(w, "bb.aa")?,
            la: EdgeBlock::load(w, "bb.la_edge", "bb.la")?,
            global: Block::load(w, "bb.global")?,
            modes: Linear::load(w, "bb.modes")?,
            modes_norm: LayerNorm::load(w, "bb.modes_norm")?,
        })
    }

    /// Write the node and mode features of every active agent into `features` (snapshot
    /// layout); slots not computed are zeroed.
    pub fn forward(
        &self,
        input: &ModelInput,
        ws: &mut Workspace,
        features: &mut [f32; SNAPSHOT_FEATURES],
    ) {
        let ag = Agents::build(input);
        ws.agents = ag;
        let n = ag.n;
        let b = &mut ws.bb;

        // 1. Node tokens u_a^t, rows a·H + t.
        for a in 0..n {
            let i = ag.slot[a];
            let (c, s, p) = (ag.c[a], ag.s[a], ag.p[a]);
            let xy = &input.agent_xy[i];
            let valid = &input.agent_valid[i];
            for t in 0..H {
                let row = &mut b.tok[(a * H + t) * TOKEN..(a * H + t + 1) * TOKEN];
                b.tmask[a * H + t] = valid[t];
                if valid[t] == 0.0 {
                    row.fill(0.0);
                    continue;
                }
                let x = Vec2::from(xy[t]);
                let rel = rot_t(c, s, x - p);
                let dx = if t > 0 && valid[t - 1] != 0.0 {
                    x - Vec2::from(xy[t - 1])
                } else {
                    Vec2::ZERO
                };
                let dl = rot_t(c, s, dx);
                row[0] = rel.x;
                row[1] = rel.y;
                row[2] = dl.x;
                row[3] = dl.y;
                row[4..].copy_from_slice(&input.agent_attr[i]);
            }
        }
        let rows = n * H;
        self.node_emb
            .forward(&b.tok, TOKEN, &mut b.zhid, &mut b.z, rows);
        for r in 0..rows {
            let t = r % H;
            for (z, e) in b.z[r * D..(r + 1) * D]
                .iter_mut()
                .zip(&self.pos_emb[t * D..(t + 1) * D])
            {
                *z += *e;
            }
        }

        // 2. Temporal: query z_a^{H−1}, keys z_a^t.
        for a in 0..n {
            b.node[a * D..(a + 1) * D].copy_from_slice(&b.z[(a * H + H - 1) * D..(a * H + H) * D]);
        }
        self.temporal.forward(
            &mut b.node[..n * D],
            n,
            &b.z,
            Keys::Grouped(H),
            &b.tmask,
            &mut ws.att,
        );

        // 3. Agent–agent: e_aj = MLP(g) + aa_nbr(n_j).
        self.aa_nbr.forward(&b.node, D, &mut b.nbr, D, n);
        for a in 0..n {
            let i = ag.slot[a];
            let (c, s, p, yaw) = (ag.c[a], ag.s[a], ag.p[a], ag.yaw[a]);
            for m in 0..K_AA {
                let e = a * K_AA + m;
                let g = &mut b.geom[e * AA_GEOM..(e + 1) * AA_GEOM];
                match ag.neighbour(input.aa_index[i][m]) {
                    Some(j) => {
                        let dj = rot_t(c, s, ag.d[j]);
                        let pj = rot_t(c, s, ag.p[j] - p);
                        let dyaw = ag.yaw[j] - yaw;
                        g.copy_from_slice(&[dj.x, dj.y, pj.x, pj.y, dyaw.cos(), dyaw.sin()]);
                        b.emask[e] = 1.0;
                        b.enbr[e] = j as i32;
                    }
                    None => {
                        g.fill(0.0);
                        b.emask[e] = 0.0;
                        b.enbr[e] = -1;
                    }
                }
            }
        }
        let ne = n * K_AA;
        self.aa_edge
            .forward(&b.geom, AA_GEOM, &mut b.zhid, &mut b.edges, ne);
        for e in 0..ne {
            if let Ok(j) = usize::try_from(b.enbr[e]) {
                for (x, y) in b.edges[e * D..(e + 1) * D]
                    .iter_mut()
                    .zip(&b.nbr[j * D..(j + 1) * D])
                {
                    *x += *y;
                }
            }
        }
        self.aa.forward(
            &mut b.node[..n * D],
            n,
            &b.edges,
            Keys::Grouped(K_AA),
            &b.emask,
            &mut ws.att,
        );

        // 4. Lane–agent (valid edges only).
        let mut ne = 0;
        b.start[0] = 0;
        for a in 0..n {
            let i = ag.slot[a];
            let (c, s, p) = (ag.c[a], ag.s[a], ag.p[a]);
            for m in 0..K_LA {
                if let Some(l) = index(input.la_index[i][m], MODEL_LANES) {
                    let g = &mut b.geom[ne * LA_GEOM..(ne + 1) * LA_GEOM];
                    let dir = rot_t(c, s, Vec2::from(input.lane_dir[l]));
                    let rel = rot_t(c, s, Vec2::from(input.lane_xy[l]) - p);
                    g[..4].copy_from_slice(&[dir.x, dir.y, rel.x, rel.y]);
                    g[4..].copy_from_slice(&input.lane_attr[l]);
                    ne += 1;
                }
            }
            b.start[a + 1] = ne as u32;
        }
        let edges = Edges {
            geom: &b.geom,
            var: LA_GEOM,
            base: self.la.bias_only(),
            bidx: &[],
            start: &b.start,
        };
        self.la
            .forward(&mut b.node[..n * D], n, &edges, &mut ws.att);

        // 5. Global: every valid agent, keys = the node features before the update.
        b.edges[..n * D].copy_from_slice(&b.node[..n * D]);
        for a in 0..n {
            b.emask[a] = input.agent_mask[ag.slot[a]];
        }
        self.global.forward(
            &mut b.node[..n * D],
            n,
            &b.edges,
            Keys::Shared(n),
            &b.emask,
            &mut ws.att,
        );

        // 6. Modes: LN(Linear(n)) reshaped [K, D] (row-major, so rows a·K + k of width D).
        self.modes.forward(&b.node, D, &mut b.modes, MODES * D, n);
        self.modes_norm.apply(&mut b.modes, D, n * MODES, false);

        // Snapshot layout.
        features.fill(0.0);
        for a in 0..n {
            let base = ag.slot[a] * (MODES + 1) * D;
            features[base..base + D].copy_from_slice(&b.node[a * D..(a + 1) * D]);
            features[base + D..base + (MODES + 1) * D]
                .copy_from_slice(&b.modes[a * MODES * D..(a + 1) * MODES * D]);
        }
    }
}

/// Buffers of the backbone, sized for every agent.
#[derive(Debug)]
pub struct Scratch {
    tok: Vec<f32>,
    tmask: Vec<f32>,
    z: Vec<f32>,
    zhid: Vec<f32>,
    node: Vec<f32>,
    nbr: Vec<f32>,
    geom: Vec<f32>,
    emask: Vec<f32>,
    enbr: Vec<i32>,
    start: Vec<u32>,
    edges: Vec<f32>,
    modes: Vec<f32>,
}

impl Default for Scratch {
    fn default() -> Self {
        let n = MODEL_AGENTS;
        let edges = n * K_AA.max(K_LA);
        Self {
            tok: vec![0.0; n * H * TOKEN],
            tmask: vec![0.0; n * H],
            z: vec![0.0; n * H * D],
            zhid: vec![0.0; (n * H).max(edges) * D],
            node: vec![0.0; n * D],
            nbr: vec![0.0; n * D],
            geom: vec![0.0; edges * AA_GEOM.max(LA_GEOM)],
            emask: vec![0.0; edges.max(n)],
            enbr: vec![-1; n * K_AA],
            start: vec![0; n + 1],
            edges: vec![0.0; edges.max(n) * D],
            modes: vec![0.0; n * MODES * D],
        }
    }
}

/// Most key rows any backbone Block projects (the temporal Block's agents × history).
pub const MAX_KEY_ROWS: usize = MODEL_AGENTS * H;
