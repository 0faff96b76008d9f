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


# ----------------------------------------------------------------------------- geometry helpers

def rot_t(c, s, v):
    """Rᵀ v for R = [[c, −s], [s, c]]: (c·vx + s·vy, −s·vx + c·vy). c, s broadcast to v[..., 0]."""
    vx, vy = v[..., 0], v[..., 1]
    return torch.stack((c * vx + s * vy, -s * vx + c * vy), dim=-1)


def rot(c, s, v):
    """R v: (c·vx − s·vy, s·vx + c·vy)."""
    vx, vy = v[..., 0], v[..., 1]
    return torch.stack((c * vx - s * vy, s * vx + c * vy), dim=-1)


def bgather(src: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Per-sample gather: src [B, M, *F], idx [B, *I] (−1 allowed, read as 0) -> [B, *I, *F]."""
    b, m = src.shape[:2]
    feat = src.shape[2:]
    flat = src.reshape(b * m, *feat)
    off = torch.arange(b, device=idx.device).view(b, *([1] * (idx.dim() - 1))) * m
    j = (idx.clamp(min=0).long() + off).reshape(-1)
    return flat.index_select(0, j).view(*idx.shape, *feat)


def geometry(inp: dict) -> dict:
    """Per-agent frame quantities shared by backbone and decoder."""
    xy = inp["agent_xy"]
    valid = inp["agent_valid"]
    yaw = inp["agent_yaw"]
    p = xy[:, :, H - 1]                                            # [B,N,2]
    c, s = torch.cos(yaw), torch.sin(yaw)                          # [B,N]
    both = (valid[:, :, H - 1] * valid[:, :, H - 2]).unsqueeze(-1)
    d = (xy[:, :, H - 1] - xy[:, :, H - 2]) * both                 # [B,N,2] (0 unless both valid)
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
        self.modes = nn.Linear(D, K * D)
        self.modes_norm = nn.LayerNorm(D, eps=1e-5)

    def forward(self, inp: dict, geo: dict):
        xy = inp["agent_xy"]                       # [B,N,H,2]
        valid = inp["agent_valid"]                 # [B,N,H]
        attr = inp["agent_attr"]                   # [B,N,5]
        b, n = xy.shape[:2]
        p, c, s, yaw, d = geo["p"], geo["c"], geo["s"], geo["yaw"], geo["d"]
        ci, si = c.unsqueeze(-1), s.unsqueeze(-1)  # [B,N,1]

        # 1. node tokens
        rel = rot_t(ci, si, xy - p.unsqueeze(2))
        step_ok = valid[:, :, 1:] * valid[:, :, :-1]
        dx = (xy[:, :, 1:] - xy[:, :, :-1]) * step_ok.unsqueeze(-1)
        dx = torch.cat((torch.zeros_like(xy[:, :, :1]), dx), dim=2)
        u = torch.cat((rel, rot_t(ci, si, dx), attr.unsqueeze(2).expand(b, n, H, AGENT_ATTR)), dim=-1)
        u = u * valid.unsqueeze(-1)
        z = self.node_emb(u) + self.pos_emb                         # [B,N,H,D]

        # 2. temporal aggregation
        nd = self.temporal(z[:, :, H - 1], z, valid)                # [B,N,D]

        # 3. agent–agent
        aa = inp["aa_index"]
        m_aa = (aa >= 0).to(nd.dtype)
        pj = bgather(p, aa)                                         # [B,N,Ka,2]
        dj = bgather(d, aa)
        yj = bgather(yaw, aa)                                       # [B,N,Ka]
        dyaw = yj - yaw.unsqueeze(-1)
        g = torch.cat((rot_t(ci, si, dj), rot_t(ci, si, pj - p.unsqueeze(2)),
                       torch.cos(dyaw).unsqueeze(-1), torch.sin(dyaw).unsqueeze(-1)), dim=-1)
        e = self.aa_edge(g) + bgather(self.aa_nbr(nd), aa)
        nd = self.aa(nd, e, m_aa)

        # 4. lane–agent
        la = inp["la_index"]
        m_la = (la >= 0).to(nd.dtype)
        lxy = bgather(inp["lane_xy"], la)                           # [B,N,Kl,2]
        ldir = bgather(inp["lane_dir"], la)
        lattr = bgather(inp["lane_attr"], la)
        g = torch.cat((rot_t(ci, si, ldir), rot_t(ci, si, lxy - p.unsqueeze(2)), lattr), dim=-1)
        nd = self.la(nd, self.la_edge(g), m_la)

        # 5. global
        nd = getattr(self, "global")(nd, nd.unsqueeze(1), inp["agent_mask"].unsqueeze(1))

        # 6. multimodal projection
        modes = self.modes_norm(self.modes(nd).view(b, n, K, D))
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

    def forward(self, inp: dict, geo: dict, node: torch.Tensor, modes: torch.Tensor,
                ego_traj: torch.Tensor | None = None, fixed: torch.Tensor | None = None):
        b, n = node.shape[:2]
        p, c, s, yaw, d = geo["p"], geo["c"], geo["s"], geo["yaw"], geo["d"]
        c3, s3 = c.view(b, n, 1), s.view(b, n, 1)                 # broadcast over K
        c4, s4 = c.view(b, n, 1, 1), s.view(b, n, 1, 1)           # over K and neighbours

        # Constant context of the chunk loop.
        aa = inp["aa_index"]                                      # [B,N,Ka]
        m_aa = (aa >= 0).to(node.dtype).unsqueeze(2)              # [B,N,1,Ka]
        dyaw = bgather(yaw, aa) - yaw.unsqueeze(-1)               # [B,N,Ka]
        cs_aa = torch.stack((torch.cos(dyaw), torch.sin(dyaw)), -1).unsqueeze(2)  # [B,N,1,Ka,2]
        ka = aa.shape[-1]

        ob = inp["obs_index"]                                     # [B,N,Ko]
        m_ob = (ob >= 0).to(node.dtype).unsqueeze(2)              # [B,N,1,Ko]
        oxy = bgather(inp["obs_xy"], ob).unsqueeze(2)             # [B,N,1,Ko,2]
        oyaw = bgather(inp["obs_yaw"], ob) - yaw.unsqueeze(-1)
        ostat = torch.cat((torch.cos(oyaw).unsqueeze(-1), torch.sin(oyaw).unsqueeze(-1),
                           bgather(inp["obs_size"], ob)), -1).unsqueeze(2)  # [B,N,1,Ko,4]
        ko = ob.shape[-1]

        c0, s0 = c[:, 0].view(b, 1, 1), s[:, 0].view(b, 1, 1)
        rxy = inp["route_xy"].unsqueeze(1)                        # [B,1,R,2]
        rstat = torch.cat((rot_t(c[:, 0].view(b, 1), s[:, 0].view(b, 1), inp["route_dir"]),
                           inp["route_attr"]), -1).unsqueeze(1)   # [B,1,R,7]
        m_r = inp["route_mask"].unsqueeze(1)                      # [B,1,R]
        nr = rxy.shape[2]

        node_e = node[:, 0].unsqueeze(1).expand(b, K, D)
        node_s = node[:, 1:].unsqueeze(2).expand(b, n - 1, K, D)

        pk = p.unsqueeze(2)                                       # [B,N,1,2]
        h = modes                                                 # [B,N,K,D]
        yhat = torch.zeros(b, n, K, 2, dtype=node.dtype, device=node.device)
        delta = (S * rot_t(c, s, d)).unsqueeze(2).expand(b, n, K, 2)

        if ego_traj is not None:
            if fixed is None:
                fixed = torch.ones(b, dtype=torch.bool, device=node.device)
            fx = fixed.view(b, 1, 1, 1, 1)
            ego_traj = ego_traj.to(node.dtype)

        locs, scales = [], []
        for ch in range(CHUNKS):
            # 1. interaction (shared parameters): geometry of neighbours j in frame σ_i
            w = rot(c3, s3, yhat) + pk                            # [B,N,K,2] scene (rel. origin)
            dsc = rot(c3, s3, delta)
            wj = bgather(w, aa).transpose(2, 3)                   # [B,N,K,Ka,2]
            dj = bgather(dsc, aa).transpose(2, 3)
            yij = rot_t(c4, s4, wj - pk.unsqueeze(3))
            dij = rot_t(c4, s4, dj)
            g = torch.cat((dij, yij - yhat.unsqueeze(3), cs_aa.expand(b, n, K, ka, 2)), -1)
            h = self.int(h, self.int_edge(g), m_aa)

            # 2. local fusion: obstacles (ego and SV parameters), route (ego)
            rel = rot_t(c4, s4, oxy - w.unsqueeze(3))             # [B,N,K,Ko,2]
            g = torch.cat((rel, ostat.expand(b, n, K, ko, 4)), -1)
            he = self.ego_obs(h[:, 0], self.ego_obs_edge(g[:, 0]), m_ob[:, 0])
            hs = self.sv_obs(h[:, 1:], self.sv_obs_edge(g[:, 1:]), m_ob[:, 1:])
            rrel = rot_t(c0, s0, rxy - w[:, 0].unsqueeze(2))      # [B,K,R,2]
            g = torch.cat((rrel, rstat.expand(b, K, nr, 2 + ROUTE_ATTR)), -1)
            he = self.ego_route(he, self.ego_route_edge(g), m_r)

            # 3. fusion
            f = self.ego_fuse(torch.cat((he, node_e, yhat[:, 0] / 10.0), -1))
            he = self.ego_fuse_norm(he + f)
            f = self.sv_fuse(torch.cat((hs, node_s, yhat[:, 1:] / 10.0), -1))
            hs = self.sv_fuse_norm(hs + f)
            h = torch.cat((he.unsqueeze(1), hs), 1)

            # 4. head
            o = torch.cat((self.ego_head(he).view(b, 1, K, S, 4),
                           self.sv_head(hs).view(b, n - 1, K, S, 4)), 1)
            loc = yhat.unsqueeze(3) + torch.cumsum(o[..., :2], dim=3)     # [B,N,K,S,2]
            scale = F.elu(o[..., 2:]) + 1.0 + 1e-3
            if ego_traj is not None:
                y = ego_traj[:, ch * S:(ch + 1) * S].view(b, 1, 1, S, 2).expand(b, 1, K, S, 2)
                loc = torch.cat((torch.where(fx, y, loc[:, :1]), loc[:, 1:]), 1)
                scale = torch.cat((torch.where(fx, torch.ones_like(y), scale[:, :1]), scale[:, 1:]), 1)
            delta = loc[:, :, :, S - 1] - yhat
            yhat = loc[:, :, :, S - 1]
            locs.append(loc)
            scales.append(scale)

        logits = torch.cat((self.ego_conf(h[:, 0]).view(b, 1, K),
                            self.sv_conf(h[:, 1:]).view(b, n - 1, K)), 1)
        if ego_traj is not None:
            logits = torch.cat((torch.where(fixed.view(b, 1, 1), torch.zeros_like(logits[:, :1]),
                                            logits[:, :1]), logits[:, 1:]), 1)
        return torch.cat(locs, 3), torch.cat(scales, 3), logits


# ----------------------------------------------------------------------------- the network

class VigilNet(nn.Module):
    def __init__(self):
        super().__init__()
        self.bb = Backbone()
        self.dec = Decoder()

    def backbone(self, inp: dict):
        return self.bb(inp, geometry(inp))

    def features(self, inp: dict) -> torch.Tensor:
        """Backbone context in the snapshot layout [B, N, 1+K, D]."""
        node, modes = self.backbone(inp)
        return torch.cat((node.unsqueeze(2), modes), 2)

    def forward(self, inp: dict, ego_traj: torch.Tensor | None = None,
                fixed: torch.Tensor | None = None, return_features: bool = False):
        geo = geometry(inp)
        node, modes = self.bb(inp, geo)
        out = self.dec(inp, geo, node, modes, ego_traj, fixed)
        if return_features:
            return out + (torch.cat((node.unsqueeze(2), modes), 2),)
        return out

    def mpp(self, inp: dict):
        return self.forward(inp)

    def cmp(self, inp: dict, ego_traj: torch.Tensor):
        return self.forward(inp, ego_traj)


def param_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
