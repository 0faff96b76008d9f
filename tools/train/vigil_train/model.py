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

from .caps import (AGENT_ATTR, CHUNK, CHUNKS, HEADS, HIDDEN, HISTORY, HORIZON, LANE_ATTR,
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


def fused_edge_attention(attn: MHA, edge: nn.Sequential, x, g, m):
    """attn(x, edge(g), m) computed without materialising per-edge keys and values.

    With e_j = W3 h_j + b3 (h_j the edge MLP's hidden ReLU(LN(W0 g_j + b0))), per head h:
    k_j = (Wk_h W3) h_j + const (the constant shifts every score of a row by the same amount,
    which softmax ignores), v_j = (Wv_h W3) h_j + (Wv_h b3 + bv_h); so the scores are
    h_j · (W3ᵀ Wk_hᵀ q_h) and the output is (Wv_h W3) Σ_j w_j h_j + (Wv_h b3 + bv_h) Σ_j w_j,
    followed by `o`. The per-head maps are folded into block-diagonal matrices so that each
    step is one matrix product. Per edge only the MLP's first layer runs. Mathematically
    identical to the reference path (a unit test holds them within float tolerance); used for
    training speed only.
    """
    hh, dh = attn.heads, attn.dh
    lin0, ln, lin3 = edge[0], edge[1], edge[3]
    dm = lin3.weight.shape[0]
    hid = F.relu(ln(F.linear(g, lin0.weight, lin0.bias)))                # [..., M, D]
    wk = attn.k.weight.view(hh, dh, dm)
    wv = attn.v.weight.view(hh, dh, dm)
    a_blk = torch.block_diag(*torch.matmul(wk, lin3.weight).unbind(0))    # [h·dh, h·D]
    q_map = attn.q.weight.t() @ a_blk                                     # [D, h·D]
    q_bias = attn.q.bias @ a_blk                                          # [h·D]
    qt = (F.linear(x, q_map.t(), q_bias)).unflatten(-1, (hh, dm))        # [..., h, D]
    s = torch.matmul(hid, qt.transpose(-1, -2)) / 4.0                     # [..., M, h]
    mm = m.unsqueeze(-1).to(s.dtype)
    s = s.masked_fill(mm == 0, -1e9)
    w = torch.softmax(s, dim=-2) * mm                                     # [..., M, h]
    hbar = torch.matmul(w.transpose(-1, -2), hid).flatten(-2)             # [..., h·D]
    wo_t = attn.o.weight.t()                                              # [D, D]
    b_blk = torch.block_diag(*torch.matmul(wv, lin3.weight).transpose(1, 2).unbind(0))  # [h·D, h·dh]
    dv = torch.matmul(wv, lin3.bias) + attn.v.bias.view(hh, dh)           # [h, dh]
    dv_blk = torch.block_diag(*dv.unsqueeze(1).unbind(0))                 # [h, h·dh]
    out = hbar @ (b_blk @ wo_t) + w.sum(-2) @ (dv_blk @ wo_t) + attn.o.bias
    return out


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

    def forward_edges(self, x, edge: nn.Sequential, g, m, fused: bool):
        """The block with keys/values e = edge(g) (an MLP): reference or fused path."""
        a = fused_edge_attention(self.attn, edge, x, g, m) if fused else self.attn(x, edge(g), m)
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

    Row order: the B ego rows (slot 0 of each sample) first, then the SV rows sample-major.
    `compact=False` takes every slot (the spec: invalid agents are computed like the others;
    used for fixtures), `compact=True` only slots with agent_mask = 1 (training speed; the
    outputs of valid agents are identical because no valid agent's neighbourhood lists an
    invalid one; a reference to an unselected slot would be masked).
    """

    def __init__(self, inp: dict, compact: bool):
        mask = inp["agent_mask"]
        b, n = mask.shape
        dev = mask.device
        sel = (mask > 0) if compact else torch.ones_like(mask, dtype=torch.bool)
        sv_b, sv_n = torch.nonzero(sel[:, 1:], as_tuple=True)
        self.b, self.n, self.ne = b, n, b
        self.rb = torch.cat((torch.arange(b, device=dev), sv_b))          # sample of each row
        self.rn = torch.cat((torch.zeros(b, dtype=torch.long, device=dev), sv_n + 1))  # slot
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
        nd = self.la.forward_edges(nd, self.la_edge, g, m_la, self.fused)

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
        # Fused edge attention (training speed); the reference path when False.
        self.fused = False

    def forward(self, inp: dict, rows: Rows, geo: dict, node: torch.Tensor, modes: torch.Tensor,
                ego_traj: torch.Tensor | None = None, fixed: torch.Tensor | None = None):
        """Rows as in `Rows` (ego rows [:B] first). Returns loc, scale [A,K,T,2], logits [A,K]."""
        a = node.shape[0]
        b = rows.ne
        fz = self.fused
        p, c, s, yaw = geo["p"], geo["c"], geo["s"], geo["yaw"]
        c3, s3 = c.view(a, 1), s.view(a, 1)                       # broadcast over K
        c4, s4 = c.view(a, 1, 1), s.view(a, 1, 1)                 # over K and neighbours

        # Constant context of the chunk loop.
        aa = rows.agents(inp["aa_index"])                         # [A,Ka]
        m_aa = (aa >= 0).to(node.dtype).unsqueeze(1)              # [A,1,Ka]
        dyaw = take(yaw, aa) - yaw.unsqueeze(-1)                  # [A,Ka]
        cs_aa = torch.stack((torch.cos(dyaw), torch.sin(dyaw)), -1).unsqueeze(1)  # [A,1,Ka,2]
        ka = aa.shape[-1]

        no = inp["obs_xy"].shape[1]
        ob = rows.items(inp["obs_index"], no)                     # [A,Ko]
        m_ob = (ob >= 0).to(node.dtype).unsqueeze(1)              # [A,1,Ko]
        oxy = take(inp["obs_xy"].reshape(-1, 2), ob).unsqueeze(1)  # [A,1,Ko,2]
        oyaw = take(inp["obs_yaw"].reshape(-1), ob) - yaw.unsqueeze(-1)
        ostat = torch.cat((torch.cos(oyaw).unsqueeze(-1), torch.sin(oyaw).unsqueeze(-1),
                           take(inp["obs_size"].reshape(-1, 2), ob)), -1).unsqueeze(1)  # [A,1,Ko,4]
        ko = ob.shape[-1]

        c0, s0 = c[:b].view(b, 1, 1), s[:b].view(b, 1, 1)
        rxy = inp["route_xy"].unsqueeze(1)                        # [B,1,R,2]
        rstat = torch.cat((rot_t(c[:b].view(b, 1), s[:b].view(b, 1), inp["route_dir"]),
                           inp["route_attr"]), -1).unsqueeze(1)   # [B,1,R,7]
        m_r = inp["route_mask"].unsqueeze(1)                      # [B,1,R]
        nr = rxy.shape[2]

        node_e = node[:b].unsqueeze(1).expand(b, K, D)
        node_s = node[b:].unsqueeze(1).expand(a - b, K, D)

        pk = p.unsqueeze(1)                                       # [A,1,2]
        h = modes                                                 # [A,K,D]
        yhat = torch.zeros(a, K, 2, dtype=node.dtype, device=node.device)
        delta = (S * rot_t(c, s, geo["d"])).unsqueeze(1).expand(a, K, 2)

        if ego_traj is not None:
            if fixed is None:
                fixed = torch.ones(b, dtype=torch.bool, device=node.device)
            fx = fixed.view(b, 1, 1, 1)
            ego_traj = ego_traj.to(node.dtype)

        locs, scales = [], []
        for ch in range(CHUNKS):
            # 1. interaction (shared parameters): geometry of neighbours j in frame σ_i
            w = rot(c3, s3, yhat) + pk                            # [A,K,2] scene (rel. origin)
            dsc = rot(c3, s3, delta)
            wj = take(w, aa).transpose(1, 2)                      # [A,K,Ka,2]
            dj = take(dsc, aa).transpose(1, 2)
            yij = rot_t(c4, s4, wj - pk.unsqueeze(2))
            dij = rot_t(c4, s4, dj)
            g = torch.cat((dij, yij - yhat.unsqueeze(2), cs_aa.expand(a, K, ka, 2)), -1)
            h = self.int.forward_edges(h, self.int_edge, g, m_aa, fz)

            # 2. local fusion: obstacles (ego and SV parameters), route (ego)
            rel = rot_t(c4, s4, oxy - w.unsqueeze(2))             # [A,K,Ko,2]
            g = torch.cat((rel, ostat.expand(a, K, ko, 4)), -1)
            he = self.ego_obs.forward_edges(h[:b], self.ego_obs_edge, g[:b], m_ob[:b], fz)
            hs = self.sv_obs.forward_edges(h[b:], self.sv_obs_edge, g[b:], m_ob[b:], fz)
            rrel = rot_t(c0, s0, rxy - w[:b].unsqueeze(2))        # [B,K,R,2]
            g = torch.cat((rrel, rstat.expand(b, K, nr, 2 + ROUTE_ATTR)), -1)
            he = self.ego_route.forward_edges(he, self.ego_route_edge, g, m_r, fz)

            # 3. fusion
            f = self.ego_fuse(torch.cat((he, node_e, yhat[:b] / 10.0), -1))
            he = self.ego_fuse_norm(he + f)
            f = self.sv_fuse(torch.cat((hs, node_s, yhat[b:] / 10.0), -1))
            hs = self.sv_fuse_norm(hs + f)
            h = torch.cat((he, hs), 0)

            # 4. head
            o = torch.cat((self.ego_head(he), self.sv_head(hs)), 0).view(a, K, S, 4)
            loc = yhat.unsqueeze(2) + torch.cumsum(o[..., :2], dim=2)     # [A,K,S,2]
            scale = F.elu(o[..., 2:]) + 1.0 + 1e-3
            if ego_traj is not None:
                y = ego_traj[:, ch * S:(ch + 1) * S].view(b, 1, S, 2).expand(b, K, S, 2)
                loc = torch.cat((torch.where(fx, y, loc[:b]), loc[b:]), 0)
                scale = torch.cat((torch.where(fx, torch.ones_like(y), scale[:b]), scale[b:]), 0)
            delta = loc[:, :, S - 1] - yhat
            yhat = loc[:, :, S - 1]
            locs.append(loc)
            scales.append(scale)

        logits = torch.cat((self.ego_conf(h[:b]), self.sv_conf(h[b:])), 0).view(a, K)
        if ego_traj is not None:
            logits = torch.cat((torch.where(fixed.view(b, 1), torch.zeros_like(logits[:b]), logits[:b]),
                                logits[b:]), 0)
        return torch.cat(locs, 2), torch.cat(scales, 2), logits


# ----------------------------------------------------------------------------- the network

class VigilNet(nn.Module):
    def __init__(self):
        super().__init__()
        self.bb = Backbone()
        self.dec = Decoder()
        self.compact = False

    def set_fast(self, on: bool = True) -> "VigilNet":
        """Training speed: fused edge attention and only valid agent rows. Off (the default)
        is the reference path of MODEL.md, used for fixtures."""
        self.bb.fused = on
        self.dec.fused = on
        self.compact = on
        return self

    def features(self, inp: dict) -> torch.Tensor:
        """Backbone context in the snapshot layout [B, N, 1+K, D]."""
        rows = Rows(inp, self.compact)
        node, modes = self.bb(inp, rows, geometry(inp, rows))
        return rows.scatter(torch.cat((node.unsqueeze(1), modes), 1))

    def forward(self, inp: dict, ego_traj: torch.Tensor | None = None,
                fixed: torch.Tensor | None = None, return_features: bool = False):
        """loc, scale [B,N,K,T,2], logits [B,N,K] (unselected slots when compact: loc 0,
        scale 1, logits 0)."""
        if self.compact:
            inp = trim_inputs(inp)
        rows = Rows(inp, self.compact)
        geo = geometry(inp, rows)
        node, modes = self.bb(inp, rows, geo)
        loc, scale, logits = self.dec(inp, rows, geo, node, modes, ego_traj, fixed)
        out = (rows.scatter(loc), rows.scatter(scale, 1.0), rows.scatter(logits))
        if return_features:
            return out + (rows.scatter(torch.cat((node.unsqueeze(1), modes), 1)),)
        return out

    def mpp(self, inp: dict):
        return self.forward(inp)

    def cmp(self, inp: dict, ego_traj: torch.Tensor):
        return self.forward(inp, ego_traj)


def param_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
