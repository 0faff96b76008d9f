"""The vigil network, exactly as services/model/MODEL.md specifies it.

Every quantity an agent uses is expressed in its own frame σ_i (HiVT-style). Everything is
batched over samples `B`, agents `N`, modes `K`; neighbourhoods are gathered with index tensors
(no Python loop over agents). The 16 decoder chunks are a Python loop.

Entry points of `VigilNet`:
- `backbone(inp)` -> node [B,N,D], modes [B,N,K,D]
- `features(inp)` -> [B,N,1+K,D] in the snapshot layout (node, then the K mode features)
- `mpp(inp)` -> loc [B,N,K,T,2], scale [B,N,K,T,2], logits [B,N,K]
- `cmp(inp, ego_traj)` -> the same with the ego rollout fixed to `ego_traj` [B,T,2]
  (ego frame σ_0, steps 1..T)
- `forward(inp, ego_traj=None, fixed=None)`: per-sample choice (`fixed` [B] bool: the samples
  whose ego rollout is fixed to `ego_traj`; used by teacher forcing in training).

`inp` is a dict of tensors with the ModelInput field names and a leading batch dimension
(floats f32, index arrays int64 or int32).
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .caps import (AGENT_ATTR, CHUNK, CHUNKS, HEADS, HIDDEN, HISTORY, HORIZON, K_AA, LANE_ATTR,
                   MODES, ROUTE_ATTR)

D = HIDDEN
K = MODES
S = CHUNK
H = HISTORY
T = HORIZON


# ----------------------------------------------------------------------------- building blocks

def mlp(inp: int) -> nn.Sequential:
    """`MLP(in)`: Linear(in, D), LayerNorm(D), ReLU, Linear(D, D) (names .0 .1 .3)."""
    return nn.Sequential(nn.Linear(inp, D), nn.LayerNorm(D, eps=1e-5), nn.ReLU(), nn.Linear(D, D))


class MHA(nn.Module):
    """Masked multi-head attention of one query over M keys/values.

    x [..., D]; e [..., M, D] and m [..., M] broadcastable against x's leading dims.
    s = q·k / 4 per head, −1e9 where masked, softmax, times the mask (a query with no valid
    key gets zero weights and the output is `o.bias`).
    """

    def __init__(self, d: int = D, heads: int = HEADS):
        super().__init__()
        self.heads = heads
        self.dh = d // heads
        self.q = nn.Linear(d, d)
        self.k = nn.Linear(d, d)
        self.v = nn.Linear(d, d)
        self.o = nn.Linear(d, d)

    def forward(self, x: torch.Tensor, e: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
        hh, dh = self.heads, self.dh
        q = self.q(x).unflatten(-1, (hh, dh))            # [..., h, dh]
        k = self.k(e).unflatten(-1, (hh, dh))            # [..., M, h, dh]
        v = self.v(e).unflatten(-1, (hh, dh))
        s = (q.unsqueeze(-3) * k).sum(-1) / 4.0          # [..., M, h]  (√16 = 4)
        mm = m.unsqueeze(-1).to(s.dtype)                 # [..., M, 1]
        s = s.masked_fill(mm == 0, -1e9)
        w = torch.softmax(s, dim=-2) * mm
        out = (w.unsqueeze(-1) * v).sum(-3)              # [..., h, dh]
        return self.o(out.flatten(-2))


class Folded:
    """The per-head products of an edge-attention Block folded once per forward pass (they
    depend only on the parameters), so each chunk's Block is three small GEMMs plus the per-edge
    work. With e_j = W3 r_j + b3 (r_j = ReLU(LN(W0 g_j + b0)), the edge MLP's hidden), per head h:
    k_j = (Wk_h W3) r_j + const (a per-query constant that softmax ignores), v_j = (Wv_h W3) r_j
    + (Wv_h b3 + bv_h). So the scores are r_j · q̃_h with q̃_h = ¼ (Wk_h W3)ᵀ q_h, and
    o(Σ_j w_j v_j) = Σ_h r̄_h (Wv_h W3)ᵀ Wo_hᵀ + Σ_h (Σ_j w_j) (Wv_h b3 + bv_h) Wo_hᵀ + bo with
    r̄_h = Σ_j w_j r_j. Per-head products (bmm of [h, D, dh] × [h, dh, D]), no block-diagonal
    matrices. Mathematically identical to MHA(x, edge(g)); used for training speed only.
    """

    def __init__(self, attn: "MHA", edge: nn.Sequential):
        hh, dh = attn.heads, attn.dh
        w3, b3 = edge[3].weight, edge[3].bias                               # [D, D], [D]
        d = w3.shape[1]
        wq = attn.q.weight.view(hh, dh, d)                                  # [h, dh, D]
        a = torch.matmul(attn.k.weight.view(hh, dh, d), w3)                 # [h, dh, D]
        # q̃ = x Mq + bq: Mq[:, h] = Wq_hᵀ A_h / 4
        self.mq = (torch.matmul(wq.transpose(1, 2), a) * 0.25).permute(1, 0, 2).reshape(d, hh * d)
        self.bq = (torch.matmul(attn.q.bias.view(hh, 1, dh), a) * 0.25).reshape(hh * d)
        wo = attn.o.weight.view(d, hh, dh).permute(1, 2, 0)                 # [h, dh, D] = Wo_hᵀ
        bv = torch.matmul(attn.v.weight.view(hh, dh, d), w3)                # [h, dh, D]
        self.mv = torch.matmul(bv.transpose(1, 2), wo).reshape(hh * d, d)   # [h·D, D]
        cv = torch.matmul(attn.v.weight.view(hh, dh, d), b3) + attn.v.bias.view(hh, dh)  # [h, dh]
        self.cv = torch.matmul(cv.unsqueeze(1), wo).squeeze(1)              # [h, D]
        self.bo = attn.o.bias
        self.heads = hh
        self.lin0, self.ln = edge[0], edge[1]


class _SkinnyLinear(torch.autograd.Function):
    """x Wᵀ + b for a layer with few inputs (edge geometry: 2–13 features), with the backward
    products ordered for the BLAS: the weight gradient as (xᵀ·g)ᵀ ([k, N]·[N, D], ~9× faster
    on CPU than gᵀ·x, [D, N]·[N, k]) and the input gradient as (W̃·gᵀ)ᵀ. Same values as
    F.linear up to summation order (training speed only)."""

    @staticmethod
    def forward(ctx, x, w, b):
        ctx.save_for_backward(x, w)
        ctx.has_b = b is not None
        return F.linear(x, w, b)

    @staticmethod
    def backward(ctx, g):
        x, w = ctx.saved_tensors
        k = w.shape[1]
        g2 = g.reshape(-1, g.shape[-1])
        gx = gw = gb = None
        if ctx.needs_input_grad[0]:
            gx = torch.matmul(w.t(), g2.t()).t().reshape(*g.shape[:-1], k)
        if ctx.needs_input_grad[1]:
            gw = torch.matmul(x.reshape(-1, k).t(), g2).t()
        if ctx.has_b and ctx.needs_input_grad[2]:
            gb = g2.sum(0)
        return gx, gw, gb


def skinny_linear(x, w, b=None):
    """`F.linear` for layers with ≤ 16 inputs, faster backward (`_SkinnyLinear`)."""
    if torch.is_grad_enabled() and (x.requires_grad or w.requires_grad):
        return _SkinnyLinear.apply(x, w, b)
    return F.linear(x, w, b)


def _edge_core(pre, lnw, lnb, x, mq, bq, mv, cv, bo, mbias, m):
    """The folded edge attention on plain tensors (so `torch.compile` can fuse it): edge hidden
    r = ReLU(LN(W0 g + b0)), scores r·q̃_h (+ mask bias), softmax · mask, r̄_h = Σ w r, output.
    Scores and weighted sums are broadcast products + reductions rather than batched matrix
    products: with 4 heads and 4–64 keys per query those are thousands of tiny GEMMs."""
    d = x.shape[-1]
    hh = bq.shape[0] // d
    hid = F.relu(F.layer_norm(pre, (d,), lnw, lnb, 1e-5))                     # [..., M, D]
    qt = (torch.matmul(x, mq) + bq).unflatten(-1, (hh, d))                    # [..., h, D]
    s = (hid.unsqueeze(-2) * qt.unsqueeze(-3)).sum(-1) + mbias                # [..., M, h]
    w = torch.softmax(s, dim=-2) * m
    hbar = (w.unsqueeze(-1) * hid.unsqueeze(-2)).sum(-3)                      # [..., h, D]
    return torch.matmul(hbar.flatten(-2), mv) + torch.matmul(w.sum(-2), cv) + bo


def _edge_core_mm(pre, lnw, lnb, x, mq, bq, mv, cv, bo, mbias, m):
    """`_edge_core` with batched matrix products for scores and weighted sums: faster than
    the broadcast form in eager mode (no [.., M, h, D] temporaries), slower than it compiled."""
    d = x.shape[-1]
    hh = bq.shape[0] // d
    hid = F.relu(F.layer_norm(pre, (d,), lnw, lnb, 1e-5))                     # [..., M, D]
    qt = (torch.matmul(x, mq) + bq).unflatten(-1, (hh, d))                    # [..., h, D]
    s = torch.matmul(hid, qt.transpose(-1, -2)) + mbias                       # [..., M, h]
    w = torch.softmax(s, dim=-2) * m
    hbar = torch.matmul(w.transpose(-1, -2), hid)                             # [..., h, D]
    return torch.matmul(hbar.flatten(-2), mv) + torch.matmul(w.sum(-2), cv) + bo


_CORE = {"fn": _edge_core_mm}


def compile_edge_attention(on: bool = True) -> None:
    """Use a `torch.compile`d (dynamic shapes) edge-attention core (the broadcast form) in the
    fast path: one compilation per tensor rank (≈ 1–3 min each on 2 cores), then every chunk's
    edge pipeline is a few fused loops instead of ~15 ATen calls and thousands of tiny GEMMs."""
    _CORE["fn"] = torch.compile(_edge_core, dynamic=True) if on else _edge_core_mm


def fused_edge_attention(f: Folded, x, g, mbias, m, pre=None):
    """attn(x, edge(g), m) in the folded form (see `Folded`); `mbias` = 0 / −1e9 (masked) and
    `m` = 1 / 0, both [..., M, 1]. `pre`: the edge MLP's first layer W0 g + b0 when the caller
    has it in a cheaper form (then `g` is unused)."""
    if pre is None:
        pre = skinny_linear(g, f.lin0.weight, f.lin0.bias)
    return _CORE["fn"](pre, f.ln.weight, f.ln.bias, x, f.mq, f.bq, f.mv, f.cv, f.bo, mbias, m)


class Block(nn.Module):
    """Post-norm transformer block: x ← norm1(x + attn(x, e, m)); x ← norm2(x + ffn(x))."""

    def __init__(self):
        super().__init__()
        self.attn = MHA()
        self.norm1 = nn.LayerNorm(D, eps=1e-5)
        self.ffn = nn.Sequential(nn.Linear(D, 2 * D), nn.ReLU(), nn.Linear(2 * D, D))
        self.norm2 = nn.LayerNorm(D, eps=1e-5)

    def forward(self, x, e, m):
        x = self.norm1(x + self.attn(x, e, m))
        return self.norm2(x + self.ffn(x))

    def forward_edges(self, x, edge: nn.Sequential, g, m):
        """The block with keys/values e = edge(g) (an MLP), reference path."""
        return self.tail(x, self.attn(x, edge(g), m))

    def forward_folded(self, x, f: Folded, g, mbias, m, pre=None):
        """The same in the folded form (fast path): `f = Folded(self.attn, edge)`."""
        return self.tail(x, fused_edge_attention(f, x, g, mbias, m, pre))

    def tail(self, x, a):
        x = self.norm1(x + a)
        return self.norm2(x + self.ffn(x))


# ----------------------------------------------------------------------------- geometry helpers

def rot_t(c, s, v):
    """Rᵀ v for R = [[c, −s], [s, c]]: (c·vx + s·vy, −s·vx + c·vy). c, s broadcast to v[..., 0]."""
    vx, vy = v[..., 0], v[..., 1]
    return torch.stack((c * vx + s * vy, -s * vx + c * vy), dim=-1)


def rot(c, s, v):
    """R v: (c·vx − s·vy, s·vx + c·vy)."""
    vx, vy = v[..., 0], v[..., 1]
    return torch.stack((c * vx - s * vy, s * vx + c * vy), dim=-1)


def take(src: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """src [A, *F], idx [*I] (−1 allowed, read as row 0) -> [*I, *F]."""
    return src.index_select(0, idx.clamp(min=0).reshape(-1)).view(*idx.shape, *src.shape[1:])


class Rows:
    """The agent rows a forward pass computes, flattened over the batch.

    Row order: the B ego rows (slot 0 of each sample) first, then the decoded SV rows
    sample-major (`nd` of them), then the SVs held at constant velocity (v2, `decoded`).
    `compact=False` takes every slot (the spec: invalid agents are computed like the others;
    used for fixtures), `compact=True` only slots with agent_mask = 1 (training speed; the
    outputs of valid agents are identical because no valid agent's neighbourhood lists an
    invalid one; a reference to an unselected slot would be masked).
    """

    def __init__(self, inp: dict, compact: bool, decoded: torch.Tensor | None = None):
        mask = inp["agent_mask"]
        b, n = mask.shape
        dev = mask.device
        sel = (mask > 0) if compact else torch.ones_like(mask, dtype=torch.bool)
        if decoded is None:
            decoded = torch.ones_like(sel)
        # SV rows: the decoded ones first, then the fixed (constant-velocity) ones.
        d_b, d_n = torch.nonzero(sel[:, 1:] & decoded[:, 1:], as_tuple=True)
        f_b, f_n = torch.nonzero(sel[:, 1:] & ~decoded[:, 1:], as_tuple=True)
        self.b, self.n, self.ne = b, n, b
        self.nd = int(d_b.shape[0])                                       # decoded SV rows
        self.rb = torch.cat((torch.arange(b, device=dev), d_b, f_b))      # sample of each row
        self.rn = torch.cat((torch.zeros(b, dtype=torch.long, device=dev), d_n + 1, f_n + 1))  # slot
        self.a = self.rb.shape[0]
        self.row_of = torch.full((b, n), -1, dtype=torch.long, device=dev)
        self.row_of[self.rb, self.rn] = torch.arange(self.a, device=dev)

    def per_row(self, x: torch.Tensor) -> torch.Tensor:
        """[B, N, …] -> [A, …]"""
        return x[self.rb, self.rn]

    def agents(self, idx: torch.Tensor) -> torch.Tensor:
        """Slot indices [B, N, M] (−1 = none) -> row indices [A, M] (−1 = none or unselected)."""
        i = self.per_row(idx).long()
        r = self.row_of[self.rb.unsqueeze(1), i.clamp(min=0)]
        return torch.where(i >= 0, r, torch.full_like(r, -1))

    def items(self, idx: torch.Tensor, count: int) -> torch.Tensor:
        """Per-sample item indices [B, N, M] (lanes, obstacles) -> flat indices into [B·count]."""
        i = self.per_row(idx).long()
        return torch.where(i >= 0, i + (self.rb * count).unsqueeze(1), torch.full_like(i, -1))

    def scatter(self, x: torch.Tensor, fill: float = 0.0) -> torch.Tensor:
        """[A, …] -> [B, N, …] (`fill` in unselected slots)."""
        out = x.new_full((self.b, self.n, *x.shape[1:]), fill)
        out[self.rb, self.rn] = x
        return out


def trim_inputs(inp: dict) -> dict:
    """Drop trailing neighbour columns and route points that are empty in the whole batch.
    Exact: a masked key gets weight 0, so removing it changes nothing (training speed)."""
    out = dict(inp)
    for k in ("aa_index", "la_index", "obs_index"):
        used = (inp[k] >= 0).reshape(-1, inp[k].shape[-1]).any(0)
        n = int(torch.nonzero(used).max()) + 1 if bool(used.any()) else 1
        out[k] = inp[k][..., :n]
    used = (inp["route_mask"] > 0).any(0)
    n = int(torch.nonzero(used).max()) + 1 if bool(used.any()) else 1
    for k in ("route_xy", "route_dir", "route_attr", "route_mask"):
        out[k] = inp[k][:, :n]
    return out


def geometry(inp: dict, rows: Rows | None = None) -> dict:
    """Per-agent frame quantities shared by backbone and decoder ([B,N,…], or [A,…] per row)."""
    xy = inp["agent_xy"]
    valid = inp["agent_valid"]
    yaw = inp["agent_yaw"]
    if rows is not None:
        xy, valid, yaw = rows.per_row(xy), rows.per_row(valid), rows.per_row(yaw)
    p = xy[..., H - 1, :]
    c, s = torch.cos(yaw), torch.sin(yaw)
    both = (valid[..., H - 1] * valid[..., H - 2]).unsqueeze(-1)
    d = (xy[..., H - 1, :] - xy[..., H - 2, :]) * both          # 0 unless both valid
    return {"p": p, "c": c, "s": s, "yaw": yaw, "d": d}


# ----------------------------------------------------------------------------- backbone

class Backbone(nn.Module):
    def __init__(self):
        super().__init__()
        self.node_emb = mlp(2 + 2 + AGENT_ATTR)
        self.pos_emb = nn.Parameter(torch.randn(H, D) * 0.02)
        self.temporal = Block()
        self.aa_edge = mlp(6)
        self.aa_nbr = nn.Linear(D, D)
        self.aa = Block()
        self.la_edge = mlp(4 + LANE_ATTR)
        self.la = Block()
        self.add_module("global", Block())
        self.fused = False
        self.modes = nn.Linear(D, K * D)
        self.modes_norm = nn.LayerNorm(D, eps=1e-5)

    def forward(self, inp: dict, rows: Rows, geo: dict):
        xy = rows.per_row(inp["agent_xy"])          # [A,H,2]
        valid = rows.per_row(inp["agent_valid"])    # [A,H]
        attr = rows.per_row(inp["agent_attr"])      # [A,5]
        a = xy.shape[0]
        p, c, s, yaw, d = geo["p"], geo["c"], geo["s"], geo["yaw"], geo["d"]
        ci, si = c.unsqueeze(-1), s.unsqueeze(-1)   # [A,1]

        # 1. node tokens
        rel = rot_t(ci, si, xy - p.unsqueeze(1))
        step_ok = valid[:, 1:] * valid[:, :-1]
        dx = (xy[:, 1:] - xy[:, :-1]) * step_ok.unsqueeze(-1)
        dx = torch.cat((torch.zeros_like(xy[:, :1]), dx), dim=1)
        u = torch.cat((rel, rot_t(ci, si, dx), attr.unsqueeze(1).expand(a, H, AGENT_ATTR)), dim=-1)
        u = u * valid.unsqueeze(-1)
        z = self.node_emb(u) + self.pos_emb                       # [A,H,D]

        # 2. temporal aggregation
        nd = self.temporal(z[:, H - 1], z, valid)                 # [A,D]

        # 3. agent–agent
        aa = rows.agents(inp["aa_index"])                         # [A,Ka] rows
        m_aa = (aa >= 0).to(nd.dtype)
        dyaw = take(yaw, aa) - yaw.unsqueeze(-1)
        g = torch.cat((rot_t(ci, si, take(d, aa)), rot_t(ci, si, take(p, aa) - p.unsqueeze(1)),
                       torch.cos(dyaw).unsqueeze(-1), torch.sin(dyaw).unsqueeze(-1)), dim=-1)
        e = self.aa_edge(g) + take(self.aa_nbr(nd), aa)
        nd = self.aa(nd, e, m_aa)

        # 4. lane–agent
        b, nl = inp["lane_xy"].shape[:2]
        la = rows.items(inp["la_index"], nl)                      # [A,Kl] into [B·L]
        m_la = (la >= 0).to(nd.dtype)
        g = torch.cat((rot_t(ci, si, take(inp["lane_dir"].reshape(b * nl, 2), la)),
                       rot_t(ci, si, take(inp["lane_xy"].reshape(b * nl, 2), la) - p.unsqueeze(1)),
                       take(inp["lane_attr"].reshape(b * nl, -1), la)), dim=-1)
        if self.fused:
            mm = m_la.unsqueeze(-1)
            nd = self.la.forward_folded(nd, Folded(self.la.attn, self.la_edge), g, (mm - 1) * 1e9, mm)
        else:
            nd = self.la.forward_edges(nd, self.la_edge, g, m_la)

        # 5. global: every valid agent of the same sample
        keys = rows.row_of[rows.rb]                               # [A,N] rows of the sample
        m_g = (keys >= 0).to(nd.dtype) * inp["agent_mask"][rows.rb]
        nd = getattr(self, "global")(nd, take(nd, keys), m_g)

        # 6. multimodal projection
        modes = self.modes_norm(self.modes(nd).view(a, K, D))
        return nd, modes


# ----------------------------------------------------------------------------- decoder

def head(out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(D, D), nn.ReLU(), nn.Linear(D, out))


class Decoder(nn.Module):
    def __init__(self):
        super().__init__()
        self.int_edge = mlp(6)
        self.int = Block()
        self.sv_obs_edge = mlp(6)
        self.sv_obs = Block()
        self.ego_obs_edge = mlp(6)
        self.ego_obs = Block()
        self.ego_route_edge = mlp(4 + ROUTE_ATTR)
        self.ego_route = Block()
        self.ego_fuse = mlp(2 * D + 2)
        self.sv_fuse = mlp(2 * D + 2)
        self.ego_fuse_norm = nn.LayerNorm(D, eps=1e-5)
        self.sv_fuse_norm = nn.LayerNorm(D, eps=1e-5)
        self.ego_head = head(4 * S)
        self.sv_head = head(4 * S)
        self.ego_conf = head(1)
        self.sv_conf = head(1)
        # The fast path (training speed); the reference path of MODEL.md when False.
        self.fused = False

    def forward(self, inp: dict, rows: Rows, geo: dict, node: torch.Tensor, modes: torch.Tensor,
                ego_traj: torch.Tensor | None = None, fixed: torch.Tensor | None = None,
                sv_chunks: int = CHUNKS, monitor_chunks: int = 0):
        """Rows as in `Rows` (ego rows [:B], decoded SV rows [B:B+nd], constant-velocity SV rows
        after). Returns loc, scale [A,K,T,2], logits [A,K] and the monitor logits [A,K]
        (`dec.sv_conf` on the decoded SVs' hidden state after chunk min(monitor_chunks,
        sv_chunks) − 1, 0 elsewhere; None when monitor_chunks is 0)."""
        if ego_traj is not None:
            b = rows.ne
            if fixed is None:
                fixed = torch.ones(b, dtype=torch.bool, device=node.device)
            ego_traj = ego_traj.to(node.dtype)
        if self.fused:
            return self._fast(inp, rows, geo, node, modes, ego_traj, fixed, sv_chunks, monitor_chunks)
        return self._reference(inp, rows, geo, node, modes, ego_traj, fixed, sv_chunks, monitor_chunks)

    # ------------------------------------------------------------------ shared pieces

    def _context(self, inp: dict, rows: Rows, geo: dict, q: torch.Tensor | None):
        """Per query row (rows `q`, all when None): neighbour rows, masks, constant geometry."""
        yaw = geo["yaw"]
        aa = rows.agents(inp["aa_index"])                         # [A,Ka]
        no = inp["obs_xy"].shape[1]
        ob = rows.items(inp["obs_index"], no)                     # [A,Ko]
        if q is not None:
            aa, ob = aa[q], ob[q]
            yq = yaw[q]
        else:
            yq = yaw
        dyaw = take(yaw, aa) - yq.unsqueeze(-1)
        ctx = {
            "aa": aa, "m_aa": (aa >= 0).to(yaw.dtype).unsqueeze(1),          # [n,1,Ka]
            "cs_aa": torch.stack((torch.cos(dyaw), torch.sin(dyaw)), -1).unsqueeze(1),  # [n,1,Ka,2]
            "m_ob": (ob >= 0).to(yaw.dtype).unsqueeze(1),                    # [n,1,Ko]
            "oxy": take(inp["obs_xy"].reshape(-1, 2), ob).unsqueeze(1),      # [n,1,Ko,2]
        }
        oyaw = take(inp["obs_yaw"].reshape(-1), ob) - yq.unsqueeze(-1)
        ctx["ostat"] = torch.cat((torch.cos(oyaw).unsqueeze(-1), torch.sin(oyaw).unsqueeze(-1),
                                  take(inp["obs_size"].reshape(-1, 2), ob)), -1).unsqueeze(1)
        return ctx

    @staticmethod
    def _int_geometry(ctx, w, dsc, yhat_q, pq, cq, sq):
        """Interaction edge geometry [n,K,Ka,6] of the query rows."""
        c4, s4 = cq.view(-1, 1, 1), sq.view(-1, 1, 1)
        wj = take(w, ctx["aa"]).transpose(1, 2)                   # [n,K,Ka,2]
        dj = take(dsc, ctx["aa"]).transpose(1, 2)
        yij = rot_t(c4, s4, wj - pq.view(-1, 1, 1, 2))
        dij = rot_t(c4, s4, dj)
        n, k, ka = wj.shape[:3]
        return torch.cat((dij, yij - yhat_q.unsqueeze(2), ctx["cs_aa"].expand(n, k, ka, 2)), -1)

    @staticmethod
    def _obs_geometry(ctx, wq, cq, sq):
        c4, s4 = cq.view(-1, 1, 1), sq.view(-1, 1, 1)
        rel = rot_t(c4, s4, ctx["oxy"] - wq.unsqueeze(2))         # [n,K,Ko,2]
        n, k, ko = rel.shape[:3]
        return torch.cat((rel, ctx["ostat"].expand(n, k, ko, 4)), -1)

    @staticmethod
    def _route_geometry(inp, wq, c0, s0, bi):
        """Route edges [n,K,R,9] of the ego rows of samples `bi` (all when None)."""
        rxy, rdir, rattr = inp["route_xy"], inp["route_dir"], inp["route_attr"]
        if bi is not None:
            rxy, rdir, rattr = rxy[bi], rdir[bi], rattr[bi]
        n, nr = rxy.shape[:2]
        c2, s2 = c0.view(n, 1), s0.view(n, 1)
        rstat = torch.cat((rot_t(c2, s2, rdir), rattr), -1).unsqueeze(1)   # [n,1,R,7]
        rrel = rot_t(c0.view(n, 1, 1), s0.view(n, 1, 1), rxy.unsqueeze(1) - wq.unsqueeze(2))
        return torch.cat((rrel, rstat.expand(n, wq.shape[1], nr, 2 + ROUTE_ATTR)), -1)

    @staticmethod
    def _u(f: "Folded", yq):
        """W0[:, :2] ŷ of the query rows [n,K,1,D] (the position part of an obstacle/route edge)."""
        return skinny_linear(yq, f.lin0.weight[:, :2]).unsqueeze(2)

    def _fuse_head(self, side: str, h, node_k, yhat_q):
        fuse, norm, hd = ((self.ego_fuse, self.ego_fuse_norm, self.ego_head) if side == "ego"
                          else (self.sv_fuse, self.sv_fuse_norm, self.sv_head))
        f = fuse(torch.cat((h, node_k, yhat_q / 10.0), -1))
        h = norm(h + f)
        o = hd(h).view(h.shape[0], K, S, 4)
        loc = yhat_q.unsqueeze(2) + torch.cumsum(o[..., :2], dim=2)     # [n,K,S,2]
        scale = F.elu(o[..., 2:]) + 1.0 + 1e-3
        return h, loc, scale

    # ------------------------------------------------------------------ reference path

    def _reference(self, inp, rows, geo, node, modes, ego_traj, fixed, sv_chunks, monitor_chunks=0):
        """MODEL.md literally: every row of every chunk is computed; rows that are not decoded
        at a chunk (SVs held at constant velocity, SVs past `sv_chunks`, a fixed ego) then take
        their prescribed values and keep their hidden state."""
        a = node.shape[0]
        b = rows.ne
        p, c, s = geo["p"], geo["c"], geo["s"]
        c3, s3 = c.view(a, 1), s.view(a, 1)
        ctx = self._context(inp, rows, geo, None)
        m_r = inp["route_mask"].unsqueeze(1)                      # [B,1,R]
        node_e = node[:b].unsqueeze(1).expand(b, K, D)
        node_s = node[b:].unsqueeze(1).expand(a - b, K, D)
        pk = p.unsqueeze(1)
        dev, dt = node.device, node.dtype
        is_dec = torch.zeros(a, dtype=torch.bool, device=dev)
        is_dec[b:b + rows.nd] = True                              # decoded SVs
        is_cv = torch.zeros(a, dtype=torch.bool, device=dev)
        is_cv[b + rows.nd:] = True
        h = modes
        yhat = torch.zeros(a, K, 2, dtype=dt, device=dev)
        delta = (S * rot_t(c, s, geo["d"])).unsqueeze(1).expand(a, K, 2)
        y_last, d_last = yhat, delta                              # state when decoding stopped
        last_scale = torch.ones(a, K, 2, dtype=dt, device=dev)
        stop = torch.where(is_cv, 0, sv_chunks).view(a, 1, 1, 1)  # chunk at which an SV stops
        frac = torch.arange(1, S + 1, dtype=dt, device=dev)
        stop = stop.to(dt)
        if ego_traj is not None:
            fx = fixed.view(b, 1, 1, 1)
        locs, scales = [], []
        h_mon = None
        for ch in range(CHUNKS):
            w = rot(c3, s3, yhat) + pk
            dsc = rot(c3, s3, delta)
            g = self._int_geometry(ctx, w, dsc, yhat, p, c, s)
            hn = self.int.forward_edges(h, self.int_edge, g, ctx["m_aa"])
            g = self._obs_geometry(ctx, w, c, s)
            he = self.ego_obs.forward_edges(hn[:b], self.ego_obs_edge, g[:b], ctx["m_ob"][:b])
            hs = self.sv_obs.forward_edges(hn[b:], self.sv_obs_edge, g[b:], ctx["m_ob"][b:])
            g = self._route_geometry(inp, w[:b], c[:b], s[:b], None)
            he = self.ego_route.forward_edges(he, self.ego_route_edge, g, m_r)
            he, le, se = self._fuse_head("ego", he, node_e, yhat[:b])
            hs, ls, ss = self._fuse_head("sv", hs, node_s, yhat[b:])
            hn, loc, scale = torch.cat((he, hs), 0), torch.cat((le, ls), 0), torch.cat((se, ss), 0)
            # SVs not decoded at this chunk: constant velocity from their last decoded state.
            live = (is_dec & (ch < sv_chunks)).view(a, 1, 1, 1)
            live[:b] = True
            u = (S * (ch - stop) + frac.view(1, 1, S, 1)) / S    # steps since they stopped, / S
            coast = y_last.unsqueeze(2) + u * d_last.unsqueeze(2)
            loc = torch.where(live, loc, coast)
            scale = torch.where(live, scale, last_scale.unsqueeze(2).expand(a, K, S, 2))
            h = torch.where(live.view(a, 1, 1), hn, h)
            if ego_traj is not None:
                y = ego_traj[:, ch * S:(ch + 1) * S].view(b, 1, S, 2).expand(b, K, S, 2)
                loc = torch.cat((torch.where(fx, y, loc[:b]), loc[b:]), 0)
                scale = torch.cat((torch.where(fx, torch.ones_like(y), scale[:b]), scale[b:]), 0)
            lv = live.view(a, 1, 1)
            delta = torch.where(lv, loc[:, :, S - 1] - yhat, delta.detach())
            yhat = torch.where(lv, loc[:, :, S - 1], loc[:, :, S - 1].detach())
            y_last = torch.where(lv, yhat, y_last)
            d_last = torch.where(lv, delta, d_last)
            last_scale = torch.where(lv, scale[:, :, S - 1], last_scale)
            locs.append(loc)
            scales.append(scale)
            if ch == monitor_chunks - 1:
                h_mon = h        # after chunk M − 1 (frozen since sv_chunks − 1 if that is earlier)

        logits = torch.cat((self.ego_conf(h[:b]), self.sv_conf(h[b:])), 0).view(a, K)
        logits = torch.where(is_cv.view(a, 1), torch.zeros_like(logits), logits)
        if ego_traj is not None:
            logits = torch.cat((torch.where(fixed.view(b, 1), torch.zeros_like(logits[:b]), logits[:b]),
                                logits[b:]), 0)
        mon = None
        if monitor_chunks > 0:
            mon = self.sv_conf(h_mon).view(a, K)
            mon = torch.where(is_dec.view(a, 1), mon, torch.zeros_like(mon))
        return torch.cat(locs, 2), torch.cat(scales, 2), logits, mon

    # ------------------------------------------------------------------ fast path

    def _fast(self, inp, rows, geo, node, modes, ego_traj, fixed, sv_chunks, monitor_chunks=0):
        """The same outputs computing only the rows decoded at each chunk: the live ego rows
        (all in MPP, none of a fixed sample) for 16 chunks, the decoded SVs for `sv_chunks`;
        SVs held at constant velocity and a fixed ego are state only (their hidden state never
        reaches another row: interaction edges carry geometry only). Edge attention in the
        folded form (`Folded`)."""
        a = node.shape[0]
        b = rows.ne
        nd = rows.nd
        p, c, s = geo["p"], geo["c"], geo["s"]
        dev, dt = node.device, node.dtype
        c3, s3 = c.view(a, 1), s.view(a, 1)
        pk = p.unsqueeze(1)
        if ego_traj is None:
            e_idx = torch.arange(b, device=dev)
        else:
            e_idx = torch.nonzero(~fixed).flatten()
        ne = int(e_idx.shape[0])
        s_idx = torch.arange(b, b + nd, device=dev)
        L = sv_chunks if nd > 0 else 0
        q_both = torch.cat((e_idx, s_idx))
        ctx_b = self._context(inp, rows, geo, q_both)
        ctx_e = {k: v[:ne] for k, v in ctx_b.items()}
        ctx_s = {k: v[ne:] for k, v in ctx_b.items()}
        fold = {n: Folded(getattr(self, n).attn, getattr(self, n + "_edge"))
                for n in ("int", "sv_obs", "ego_obs", "ego_route")}

        def mb(m):
            mm = m.unsqueeze(-1)
            return (mm - 1) * 1e9, mm

        int_b, int_e = mb(ctx_b["m_aa"]), mb(ctx_e["m_aa"])
        obs_e, obs_s = mb(ctx_e["m_ob"]), mb(ctx_s["m_ob"])
        rte = mb(inp["route_mask"][e_idx].unsqueeze(1))
        pe, ce, se = p[e_idx], c[e_idx], s[e_idx]
        ps, cs, ss = p[b:b + nd], c[b:b + nd], s[b:b + nd]
        pb, cb, sb = torch.cat((pe, ps)), torch.cat((ce, cs)), torch.cat((se, ss))
        node_e = node[e_idx].unsqueeze(1).expand(ne, K, D)
        node_s = node[b:b + nd].unsqueeze(1).expand(nd, K, D)

        # Obstacle and route edges: Rᵀ_i(o − w_ik) = Rᵀ_i(o − p_i) − ŷ_ik, so the first layer is
        # a constant per (query agent, key) minus W0[:, :2] ŷ_ik: one broadcast per chunk.
        zero_e = torch.zeros(ne, 1, 2, dtype=dt, device=dev)
        base_obs_e = skinny_linear(self._obs_geometry(ctx_e, zero_e + pe.unsqueeze(1), ce, se),
                              fold["ego_obs"].lin0.weight, fold["ego_obs"].lin0.bias)   # [ne,1,Ko,D]
        base_rte = skinny_linear(self._route_geometry(inp, zero_e + pe.unsqueeze(1), ce, se, e_idx),
                            fold["ego_route"].lin0.weight, fold["ego_route"].lin0.bias)  # [ne,1,R,D]
        base_obs_s = skinny_linear(self._obs_geometry(ctx_s, torch.zeros(nd, 1, 2, dtype=dt, device=dev)
                                                 + ps.unsqueeze(1), cs, ss),
                              fold["sv_obs"].lin0.weight, fold["sv_obs"].lin0.bias)     # [nd,1,Ko,D]

        he, hs = modes[e_idx], modes[b:b + nd]
        d0 = (S * rot_t(c, s, geo["d"])).unsqueeze(1).expand(a, K, 2)
        yhat = torch.zeros(a, K, 2, dtype=dt, device=dev)
        delta = d0
        d_cv = d0[b + nd:]
        frac = torch.arange(1, S + 1, dtype=dt, device=dev).view(1, 1, S, 1) / S
        if ego_traj is not None:
            yfix = ego_traj.view(b, 1, CHUNKS, S, 2)
        locs_e, scales_e, locs_s, scales_s = [], [], [], []
        y_stop = d_stop = sc_stop = None
        hs_mon = None
        n_chunks = CHUNKS if ne > 0 else L
        for ch in range(n_chunks):
            sv_live = ch < L
            w = rot(c3, s3, yhat) + pk
            dsc = rot(c3, s3, delta)
            # 1. interaction of the live rows
            if sv_live:
                g = self._int_geometry(ctx_b, w, dsc, yhat[q_both], pb, cb, sb)
                hq = self.int.forward_folded(torch.cat((he, hs)), fold["int"], g, *int_b)
                he, hs = hq[:ne], hq[ne:]
            else:
                g = self._int_geometry(ctx_e, w, dsc, yhat[e_idx], pe, ce, se)
                he = self.int.forward_folded(he, fold["int"], g, *int_e)
            # 2.–4. ego: obstacles, route, fusion, head
            if ne > 0:
                ye = yhat[e_idx]
                he = self.ego_obs.forward_folded(he, fold["ego_obs"], None, *obs_e,
                                                 pre=base_obs_e - self._u(fold["ego_obs"], ye))
                he = self.ego_route.forward_folded(he, fold["ego_route"], None, *rte,
                                                   pre=base_rte - self._u(fold["ego_route"], ye))
                he, le, sce = self._fuse_head("ego", he, node_e, ye)
                locs_e.append(le)
                scales_e.append(sce)
            # SVs
            if sv_live:
                ys = yhat[b:b + nd]
                hs = self.sv_obs.forward_folded(hs, fold["sv_obs"], None, *obs_s,
                                                pre=base_obs_s - self._u(fold["sv_obs"], ys))
                hs, ls, scs = self._fuse_head("sv", hs, node_s, ys)
                locs_s.append(ls)
                scales_s.append(scs)
            # state for the next chunk
            if ego_traj is None:
                ye_new = le[:, :, S - 1]
            else:
                ye_new = yfix[:, :, ch, S - 1].expand(b, K, 2)
                if ne > 0:
                    ye_new = torch.index_copy(ye_new, 0, e_idx, le[:, :, S - 1])
            if sv_live:
                ys_new = ls[:, :, S - 1]
                ds_new = ys_new - yhat[b:b + nd]
                if ch == L - 1:
                    y_stop, d_stop, sc_stop = ys_new, ds_new, scs[:, :, S - 1]
            else:
                # Held at its last chunk's displacement: a fixed input to the ego's later chunks
                # (as the ego is to the SVs in CMP). No gradient through it: the ego's loss would
                # otherwise reach the SV's last chunk amplified by up to (16 − L)×.
                ys_new = (y_stop + float(ch + 1 - L) * d_stop).detach()
                ds_new = d_stop.detach()
            if ch == monitor_chunks - 1:
                hs_mon = hs      # after chunk M − 1 (unchanged since L − 1 if that is earlier)
            y_cv = float(ch + 1) * d_cv
            de_new = ye_new - yhat[:b]
            yhat = torch.cat((ye_new, ys_new, y_cv), 0)
            delta = torch.cat((de_new, ds_new, d_cv), 0)

        # Outputs: ego
        t_all = torch.arange(1, T + 1, dtype=dt, device=dev)
        if ego_traj is None:
            loc_e = torch.cat(locs_e, 2)
            scale_e = torch.cat(scales_e, 2)
            logit_e = self.ego_conf(he).view(b, K)
        else:
            loc_e = ego_traj.view(b, 1, T, 2).expand(b, K, T, 2)
            scale_e = torch.ones_like(loc_e)
            logit_e = torch.zeros(b, K, dtype=dt, device=dev)
            if ne > 0:
                loc_e = torch.index_copy(loc_e, 0, e_idx, torch.cat(locs_e, 2))
                scale_e = torch.index_copy(scale_e, 0, e_idx, torch.cat(scales_e, 2))
                logit_e = torch.index_copy(logit_e, 0, e_idx, self.ego_conf(he).view(ne, K))
        parts_l, parts_s, parts_g = [loc_e], [scale_e], [logit_e]
        # decoded SVs: decoded steps, then constant velocity from the last decoded state
        if nd > 0:
            tail = T - S * L
            ls = torch.cat(locs_s, 2)
            scs = torch.cat(scales_s, 2)
            if tail > 0:
                u = (t_all[:tail] / S).view(1, 1, tail, 1)
                ls = torch.cat((ls, y_stop.unsqueeze(2) + u * d_stop.unsqueeze(2)), 2)
                scs = torch.cat((scs, sc_stop.unsqueeze(2).expand(nd, K, tail, 2)), 2)
            parts_l.append(ls)
            parts_s.append(scs)
            parts_g.append(self.sv_conf(hs).view(nd, K))
        # SVs at constant velocity
        ncv = a - b - nd
        if ncv > 0:
            u = (t_all / S).view(1, 1, T, 1)
            parts_l.append(u * d_cv.unsqueeze(2))
            parts_s.append(torch.ones(ncv, K, T, 2, dtype=dt, device=dev))
            parts_g.append(torch.zeros(ncv, K, dtype=dt, device=dev))
        mon = None
        if monitor_chunks > 0:
            # The loop ended before chunk M − 1 only in CMP with L < M: the state after L − 1.
            hm = hs if hs_mon is None else hs_mon
            mon = torch.zeros(a, K, dtype=dt, device=dev)
            if nd > 0:
                mon = torch.cat((mon[:b], self.sv_conf(hm).view(nd, K), mon[b + nd:]), 0)
        return torch.cat(parts_l, 0), torch.cat(parts_s, 0), torch.cat(parts_g, 0), mon


# ----------------------------------------------------------------------------- the network

DECODE_MODES = ("all", "ego_neighbours")


def decoded_svs(inp: dict, decode: str, neighbours: int = K_AA) -> torch.Tensor:
    """[B, N] bool: the slots whose SV rows the decoder decodes. `all` (v1): every SV slot;
    `ego_neighbours` (v2): the slots of the first `neighbours` entries of the ego's neighbour
    list aa_index[:, 0] (ranked by closest approach, features v2; ≤ K_AA). Slot 0 (the ego) is
    never an SV."""
    mask = inp["agent_mask"]
    b, n = mask.shape
    if decode == "all":
        d = torch.ones(b, n, dtype=torch.bool, device=mask.device)
    elif decode == "ego_neighbours":
        idx = inp["aa_index"][:, 0, :neighbours].long()                  # [B, ≤ Ka]
        cnt = torch.zeros(b, n, dtype=torch.long, device=mask.device)
        cnt.scatter_add_(1, idx.clamp(min=0), (idx >= 0).long())
        d = cnt > 0
    else:
        raise ValueError(f"decode = {decode!r}, expected one of {DECODE_MODES}")
    d[:, 0] = False
    return d


class VigilNet(nn.Module):
    """The network. `sv_chunks` (SV rows decoded for chunks 0..sv_chunks−1, then constant
    velocity), `decode` (`all` | `ego_neighbours`) and `monitor_chunks` (v3: the horizon whose
    SV confidence is trained too, 0 = none) are the version-dependent settings of model.json
    (v1: 16, all, 0; v2: 6, ego_neighbours, 0; v3: 16, ego_neighbours, 6); with
    `ego_neighbours`, `decode_neighbours` caps the decoded SVs at the first entries of the
    ego's ranked neighbour list (default all K_AA = 8; model.json writes it when smaller). The
    parameters are the same."""

    def __init__(self, sv_chunks: int = CHUNKS, decode: str = "all", monitor_chunks: int = 0,
                 decode_neighbours: int = K_AA):
        super().__init__()
        if not 1 <= decode_neighbours <= K_AA:
            raise ValueError(f"decode_neighbours = {decode_neighbours}, expected 1..{K_AA}")
        if decode_neighbours != K_AA and decode != "ego_neighbours":
            raise ValueError("decode_neighbours applies to decode = ego_neighbours only")
        if not 1 <= sv_chunks <= CHUNKS:
            raise ValueError(f"sv_chunks = {sv_chunks}, expected 1..{CHUNKS}")
        if decode not in DECODE_MODES:
            raise ValueError(f"decode = {decode!r}, expected one of {DECODE_MODES}")
        if not 0 <= monitor_chunks <= CHUNKS:
            raise ValueError(f"monitor_chunks = {monitor_chunks}, expected 0..{CHUNKS}")
        self.bb = Backbone()
        self.dec = Decoder()
        self.compact = False
        self.sv_chunks = sv_chunks
        self.decode = decode
        self.monitor_chunks = monitor_chunks
        self.decode_neighbours = decode_neighbours

    @property
    def sv_steps(self) -> int:
        """Output steps of an SV that come from its decoder (the SV horizon)."""
        return S * self.sv_chunks

    def settings(self) -> dict:
        st = {"sv_chunks": self.sv_chunks, "decode": self.decode}
        if self.monitor_chunks:
            st["monitor_chunks"] = self.monitor_chunks
        if self.decode_neighbours != K_AA:
            st["decode_neighbours"] = self.decode_neighbours
        return st

    def set_fast(self, on: bool = True) -> "VigilNet":
        """Training speed: only valid agent rows, only the rows decoded at each chunk, folded
        edge attention. Off (the default) is the reference path of MODEL.md, used for fixtures."""
        self.bb.fused = on
        self.dec.fused = on
        self.compact = on
        return self

    def decoded(self, inp: dict) -> torch.Tensor:
        """[B, N] bool: the SV slots this model decodes (`decoded_svs`)."""
        return decoded_svs(inp, self.decode, self.decode_neighbours)

    def features(self, inp: dict) -> torch.Tensor:
        """Backbone context in the snapshot layout [B, N, 1+K, D]."""
        rows = Rows(inp, self.compact)
        node, modes = self.bb(inp, rows, geometry(inp, rows))
        return rows.scatter(torch.cat((node.unsqueeze(1), modes), 1))

    def forward(self, inp: dict, ego_traj: torch.Tensor | None = None,
                fixed: torch.Tensor | None = None, return_features: bool = False,
                monitor: bool = False, chunks: int | None = None):
        """loc, scale [B,N,K,T,2], logits [B,N,K] (unselected slots when compact: loc 0,
        scale 1, logits 0); with `monitor` also the monitor logits [B,N,K] (v3, MODEL.md "v3";
        zeros when the model has no `monitor_chunks`). `chunks`: CMP limited to that many chunks
        (Rust `decode_cmp_chunks`), SVs decoded for min(sv_chunks, chunks)."""
        if self.compact:
            inp = trim_inputs(inp)
        rows = Rows(inp, self.compact, self.decoded(inp))
        geo = geometry(inp, rows)
        node, modes = self.bb(inp, rows, geo)
        svc = self.sv_chunks if chunks is None else max(1, min(self.sv_chunks, chunks))
        mc = self.monitor_chunks if monitor else 0
        if monitor and mc == 0:
            mc = svc      # no monitor horizon: the logits after the last decoded chunk
        loc, scale, logits, mon = self.dec(inp, rows, geo, node, modes, ego_traj, fixed, svc, mc)
        out = (rows.scatter(loc), rows.scatter(scale, 1.0), rows.scatter(logits))
        if monitor:
            out = out + (rows.scatter(mon),)
        if return_features:
            return out + (rows.scatter(torch.cat((node.unsqueeze(1), modes), 1)),)
        return out

    def mpp(self, inp: dict):
        return self.forward(inp)

    def cmp(self, inp: dict, ego_traj: torch.Tensor):
        return self.forward(inp, ego_traj)

    def cmp_chunks(self, inp: dict, ego_traj: torch.Tensor, chunks: int):
        """CMP limited to `chunks` chunks (Rust `Model::decode_cmp_chunks`)."""
        return self.forward(inp, ego_traj, chunks=chunks)


def param_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
