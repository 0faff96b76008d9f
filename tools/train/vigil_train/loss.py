"""The paper's loss (§3.4) as MODEL.md "Loss" and its [train] clarifications state it, and the
open-loop metrics used by validation and evaluate.py.

    L = L_reg(k*) + L_reg(k°) + α₁ L_conf + α₂ L_obs
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from .caps import HORIZON, K
from .model import decoded_svs, geometry, rot_t

ALPHA_CONF = 1.0
ALPHA_OBS = 0.1
SOFT_A = 1.0
OBS_NEAR = 10.0     # m from the ego's GT path
OBS_FLOOR = 3.0     # m from μ


def local_gt(batch: dict, geo: dict) -> torch.Tensor:
    """Ground truth in each agent's frame: ȳ_i^t = Rᵀ_i (y_i^t − p_i), [B,N,T,2]."""
    c, s = geo["c"].unsqueeze(-1), geo["s"].unsqueeze(-1)
    return rot_t(c, s, batch["fut_xy"] - geo["p"].unsqueeze(2))


def last_valid(v: torch.Tensor) -> torch.Tensor:
    """Index of the last valid step [B,N] (0 when none)."""
    t = torch.arange(1, v.shape[-1] + 1, device=v.device, dtype=v.dtype)
    return ((v > 0) * t).argmax(-1)


def at_step(x: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
    """x [B,N,K,T,2] at step tau [B,N] -> [B,N,K,2]."""
    b, n, k = x.shape[:3]
    idx = tau.view(b, n, 1, 1, 1).expand(b, n, k, 1, 2)
    return x.gather(3, idx).squeeze(3)


def pick_mode(x: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    """x [B,N,K,...] at mode k [B,N] -> [B,N,...]."""
    shape = x.shape
    idx = k.view(shape[0], shape[1], 1, *([1] * (x.dim() - 3))).expand(shape[0], shape[1], 1, *shape[3:])
    return x.gather(2, idx).squeeze(2)


def teacher_mask(batch: dict, rho: float, gen: torch.Generator | None = None) -> torch.Tensor:
    """round(ρ·B) samples at random among those whose ego future is valid at every step."""
    ok = (batch["fut_valid"][:, 0] > 0).all(-1)
    b = ok.shape[0]
    n = int(round(rho * b))
    fixed = torch.zeros(b, dtype=torch.bool)
    cand = torch.nonzero(ok).flatten()
    if n > 0 and len(cand) > 0:
        perm = cand[torch.randperm(len(cand), generator=gen)[:n]]
        fixed[perm] = True
    return fixed


EGO_SOFT_A = 2.0   # per metre of ADE (v2 ego confidence labels; see MODEL.md "Loss v2")


def _reg_terms(nll, k_star, k_conf, vw):
    """Σ NLL of modes k* and k° over the weighted steps vw [B,N,T], each ÷ Σ vw."""
    cnt = vw.sum().clamp(min=1.0)
    return (pick_mode(nll, k_star) * vw).sum() / cnt, (pick_mode(nll, k_conf) * vw).sum() / cnt


def _obs_term(loc, scale, k_conf, y, v, batch, geo, ego_w):
    """The bounded obstacle penalty on the ego's most confident mode (MPP samples)."""
    b = loc.shape[0]
    c0, s0 = geo["c"][:, 0].view(b, 1), geo["s"][:, 0].view(b, 1)
    ob = rot_t(c0, s0, batch["obs_xy"] - geo["p"][:, :1])       # [B,O,2] in σ_0
    v0 = v[:, 0]                                                # [B,T]
    dist = (y[:, 0].unsqueeze(2) - ob.unsqueeze(1)).norm(dim=-1)            # [B,T,O]
    dist = torch.where(v0.unsqueeze(-1) > 0, dist, torch.full_like(dist, math.inf))
    near = (dist.min(1).values <= OBS_NEAR) & (batch["obs_mask"] > 0)       # [B,O]
    mu = pick_mode(loc[:, :1], k_conf[:, :1]).squeeze(1)        # [B,T,2]
    bs = pick_mode(scale[:, :1], k_conf[:, :1]).squeeze(1).detach()
    u = ob.unsqueeze(1) - mu.unsqueeze(2)                       # [B,T,O,2]
    r = u.norm(dim=-1, keepdim=True)
    u = torch.where(r < OBS_FLOOR, u, (u * OBS_FLOOR / r.clamp(min=1e-6)).detach())
    logd = (-torch.log(2 * bs).unsqueeze(2) - u.abs() / bs.unsqueeze(2)).sum(-1)   # [B,T,O]
    ow = near.unsqueeze(1).to(v.dtype) * v0.unsqueeze(-1) * ego_w.view(b, 1, 1)
    return (logd * ow).sum() / ow.sum().clamp(min=1.0)


def loss(out, batch: dict, geo: dict, fixed: torch.Tensor | None = None, objective: str = "v1",
         sv_steps: int = HORIZON, decoded: torch.Tensor | None = None, ego_weight: float = 1.0,
         ego_soft_a: float = EGO_SOFT_A, monitor_steps: int = 0):
    """Total loss and its parts (floats) for one batch. `fixed` [B]: teacher-forced samples.

    `objective="v1"`: MODEL.md "Loss" (every agent-step averaged together, labels from the
    endpoint). `"v2"` (MODEL.md "Loss v2"): SV terms over the decoded SVs (`decoded` [B,N]) and
    steps ≤ `sv_steps` only; the ego's terms averaged over the ego samples on their own and
    added with `ego_weight`; ego confidence labels softmax(−a·ADE_k) over the whole horizon.
    `"v3"` (MODEL.md "Loss v3"): v2 plus the monitor terms on `out[3]` (the monitor logits):
    soft labels from the endpoint within the first `monitor_steps` steps and L_reg of the mode
    they select over those steps.
    """
    loc, scale, logits = out[:3]
    b, n = logits.shape[:2]
    y = local_gt(batch, geo)                                     # [B,N,T,2]
    v = batch["fut_valid"]                                       # [B,N,T]
    if objective in ("v2", "v3"):
        v = v.clone()
        v[:, 1:, sv_steps:] = 0.0                                # SVs: their horizon only
    has = batch["agent_mask"] * (v.sum(-1) > 0)                  # [B,N]
    w = has.clone()
    if fixed is not None:
        w[:, 0] = w[:, 0] * (~fixed).to(w.dtype)
    if objective in ("v2", "v3") and decoded is not None:
        w[:, 1:] = w[:, 1:] * decoded[:, 1:].to(w.dtype)

    if objective == "v1":
        nll, k_star, k_conf, logp, q = _mode_terms(loc, scale, logits, y, v)
        vw = v * w.unsqueeze(-1)
        l_star, l_conf_mode = _reg_terms(nll, k_star, k_conf, vw)
        l_reg = l_star + l_conf_mode
        l_cls = -((q * logp).sum(-1) * w).sum() / (K * w.sum().clamp(min=1.0))
        l_obs = _obs_term(loc, scale, k_conf, y, v, batch, geo, w[:, 0])
        total = l_reg + ALPHA_CONF * l_cls + ALPHA_OBS * l_obs
        parts = {"loss": total.item(), "reg_star": l_star.item(), "reg_conf": l_conf_mode.item(),
                 "conf": l_cls.item(), "obs": l_obs.item()}
        return total, parts
    if objective not in ("v2", "v3"):
        raise ValueError(f"objective {objective!r}")

    # SVs: only the rows in the loss (weight > 0; the others add nothing to any SV term), as
    # one pseudo-sample [1, R, …] — the padded [B, 33, K, T, 2] tensors cost more than the model.
    ws = w.clone()
    ws[:, 0] = 0.0
    bi, ni = torch.nonzero(ws > 0, as_tuple=True)

    def sv_rows(x):
        return x[bi, ni].unsqueeze(0)

    ls_, ss_, gs_, ys_, vs_, wss = (sv_rows(x) for x in (loc, scale, logits, y, v, ws))
    nll_s, ks_s, kc_s, logp_s, q_s = _mode_terms(ls_, ss_, gs_, ys_, vs_)
    vws = vs_ * wss.unsqueeze(-1)
    sv_star, sv_confm = _reg_terms(nll_s, ks_s, kc_s, vws)
    sv_cls = -((q_s * logp_s).sum(-1) * wss).sum() / (K * wss.sum().clamp(min=1.0))
    l_sv = sv_star + sv_confm + ALPHA_CONF * sv_cls
    mon_parts = {}
    if objective == "v3":
        if len(out) < 4 or out[3] is None or monitor_steps <= 0:
            raise ValueError("objective v3 needs the monitor logits (out[3]) and monitor_steps > 0")
        l_mon, mon_parts = _monitor_terms(sv_rows(out[3]), ls_, nll_s, ys_, vs_, wss, monitor_steps)
        l_sv = l_sv + l_mon
    # ego: its own averages (MPP samples with a future), slot 0 only
    loc_e, y_e, v_e = loc[:, :1], y[:, :1], v[:, :1]
    nll_e, ks_e, kc_e, logp_e, _ = _mode_terms(loc_e, scale[:, :1], logits[:, :1], y_e, v_e)
    we = w[:, :1]
    vwe = v_e * we.unsqueeze(-1)
    e_star, e_confm = _reg_terms(nll_e, ks_e, kc_e, vwe)
    err = (loc_e - y_e.unsqueeze(2)).norm(dim=-1)                # [B,1,K,T]
    ade = (err * v_e.unsqueeze(2)).sum(-1) / v_e.sum(-1, keepdim=True).clamp(min=1.0)
    qe = torch.softmax(-ego_soft_a * ade, -1).detach()          # [B,1,K]
    e_cls = -((qe * logp_e).sum(-1) * we).sum() / (K * we.sum().clamp(min=1.0))
    e_obs = _obs_term(loc_e, scale[:, :1], kc_e, y_e, v_e, batch, geo, w[:, 0])
    l_ego = e_star + e_confm + ALPHA_CONF * e_cls + ALPHA_OBS * e_obs
    total = l_sv + ego_weight * l_ego
    parts = {"loss": total.item(), "reg_star": sv_star.item(), "reg_conf": sv_confm.item(),
             "conf": sv_cls.item(), "ego_reg_star": e_star.item(), "ego_reg_conf": e_confm.item(),
             "ego_conf": e_cls.item(), "obs": e_obs.item(), **mon_parts}
    return total, parts


def _mode_terms(loc, scale, logits, y, v):
    """Per agent row of [B,N,K,T,2] outputs: the Laplace NLL per mode and step [B,N,K,T], the
    mode k* closest at the last valid step, the most confident mode k°, log softmax of the
    logits and the endpoint soft labels q = softmax(−a‖loc_τ − ȳ_τ‖₁)."""
    b, n = logits.shape[:2]
    tau = last_valid(v)
    y_tau = y.gather(2, tau.view(b, n, 1, 1).expand(b, n, 1, 2)).squeeze(2)   # [B,N,2]
    diff_tau = at_step(loc, tau) - y_tau.unsqueeze(2)           # [B,N,K,2]
    k_star = diff_tau.norm(dim=-1).argmin(-1)                    # [B,N]
    k_conf = logits.argmax(-1)
    nll = (torch.log(2 * scale) + (y.unsqueeze(2) - loc).abs() / scale).sum(-1)   # [B,N,K,T]
    logp = F.log_softmax(logits, -1)
    q = torch.softmax(-SOFT_A * diff_tau.abs().sum(-1), -1).detach()          # endpoint labels
    return nll, k_star, k_conf, logp, q


def _monitor_terms(mon, loc, nll, y, v, ws, steps: int):
    """The SV confidence at the monitor's horizon (MODEL.md "Loss v3"): for the SVs in the loss
    (`ws` [B,N]) with a valid step within the first `steps`, τ_M = the last such step, labels
    q = softmax(−a‖loc_τM − ȳ_τM‖₁) (a = 1, as the SVs' endpoint labels), L_conf on log
    softmax(mon), and L_reg (NLL over steps ≤ `steps`) of the mode the monitor picks,
    argmax mon. Returns the sum (α₁ on L_conf) and its parts."""
    b, n = mon.shape[:2]
    vm = v.clone()
    vm[:, :, steps:] = 0.0
    wm = ws * (vm.sum(-1) > 0).to(ws.dtype)
    tau = last_valid(vm)
    y_tau = y.gather(2, tau.view(b, n, 1, 1).expand(b, n, 1, 2)).squeeze(2)
    diff = at_step(loc, tau) - y_tau.unsqueeze(2)
    q = torch.softmax(-SOFT_A * diff.abs().sum(-1), -1).detach()
    cls = -((q * F.log_softmax(mon, -1)).sum(-1) * wm).sum() / (K * wm.sum().clamp(min=1.0))
    vw = vm * wm.unsqueeze(-1)
    reg = (pick_mode(nll, mon.argmax(-1)) * vw).sum() / vw.sum().clamp(min=1.0)
    return reg + ALPHA_CONF * cls, {"mon_reg": reg.item(), "mon_conf": cls.item()}


# ----------------------------------------------------------------------------- metrics

def cv_baseline(geo: dict, t: int = HORIZON) -> torch.Tensor:
    """Constant velocity in each agent's frame: step s at s · Rᵀ_i d_i, [B,N,T,2]."""
    d = rot_t(geo["c"], geo["s"], geo["d"])                      # [B,N,2]
    steps = torch.arange(1, t + 1, dtype=d.dtype).view(1, 1, t, 1)
    return d.unsqueeze(2) * steps


class Metrics:
    """Accumulates open-loop metrics (sums and counts) over batches."""

    def __init__(self):
        self.s = {}

    def add(self, name, total, count):
        a, c = self.s.get(name, (0.0, 0.0))
        self.s[name] = (a + float(total), c + float(count))

    def result(self) -> dict:
        return {k: (a / c if c > 0 else float("nan")) for k, (a, c) in self.s.items()}

    def update(self, out, batch, geo, prefix="", cv=True, ego=True, sv=True, select=None,
               sv_steps: int = HORIZON):
        """Ego metrics over the whole horizon; SV metrics over steps ≤ `sv_steps` (the SV
        horizon), for every valid SV (`sv_*`) and for the ego's neighbours aa_index[:, 0]
        (`nb_sv_*`, the SVs a v2 model decodes); `select` [B] restricts the samples."""
        loc, scale, logits = out
        b, n = logits.shape[:2]
        y = local_gt(batch, geo)
        v = batch["fut_valid"].clone()
        v[:, 1:, sv_steps:] = 0.0
        has = batch["agent_mask"] * (v.sum(-1) > 0)
        if select is not None:
            has = has * select.view(b, 1).to(has.dtype)
        nb = decoded_svs(batch, "ego_neighbours").to(has.dtype)
        tau = last_valid(v)
        err = (loc - y.unsqueeze(2)).norm(dim=-1)               # [B,N,K,T]
        vt = v.sum(-1).clamp(min=1.0)
        ade_k = (err * v.unsqueeze(2)).sum(-1) / vt.unsqueeze(-1)   # [B,N,K]
        fde_k = err.gather(3, tau.view(b, n, 1, 1).expand(b, n, K, 1)).squeeze(-1)
        top = logits.argmax(-1)
        ade_top = pick_mode(ade_k, top)
        fde_top = pick_mode(fde_k, top)
        if ego:
            he = has[:, 0]
            self.add(prefix + "ego_ade", (ade_top[:, 0] * he).sum(), he.sum())
            self.add(prefix + "ego_fde", (fde_top[:, 0] * he).sum(), he.sum())
            self.add(prefix + "ego_minade", (ade_k[:, 0].min(-1).values * he).sum(), he.sum())
        if sv:
            for pre, hs in (("", has[:, 1:]), ("nb_", has[:, 1:] * nb[:, 1:])):
                cnt = hs.sum()
                self.add(prefix + pre + "sv_minade", (ade_k[:, 1:].min(-1).values * hs).sum(), cnt)
                mf = fde_k[:, 1:].min(-1).values
                self.add(prefix + pre + "sv_minfde", (mf * hs).sum(), cnt)
                self.add(prefix + pre + "sv_miss2", ((mf > 2.0).to(hs.dtype) * hs).sum(), cnt)
                self.add(prefix + pre + "sv_ade", (ade_top[:, 1:] * hs).sum(), cnt)
                self.add(prefix + pre + "sv_fde", (fde_top[:, 1:] * hs).sum(), cnt)
        if cv:
            cvl = cv_baseline(geo)
            e = (cvl - y).norm(dim=-1)                          # [B,N,T]
            ade = (e * v).sum(-1) / vt
            fde = e.gather(2, tau.view(b, n, 1)).squeeze(-1)
            if ego:
                he = has[:, 0]
                self.add("cv_ego_ade", (ade[:, 0] * he).sum(), he.sum())
                self.add("cv_ego_fde", (fde[:, 0] * he).sum(), he.sum())
            if sv:
                for pre, hs in (("", has[:, 1:]), ("nb_", has[:, 1:] * nb[:, 1:])):
                    self.add("cv_" + pre + "sv_ade", (ade[:, 1:] * hs).sum(), hs.sum())
                    self.add("cv_" + pre + "sv_fde", (fde[:, 1:] * hs).sum(), hs.sum())
                    self.add("cv_" + pre + "sv_miss2", ((fde[:, 1:] > 2.0).to(hs.dtype) * hs).sum(), hs.sum())


SV_EVAL_STEPS = 30   # 3 s: the monitor's horizon and the v2 SV horizon
MONITOR_CHUNKS = 6   # the monitor decodes CMP to 3 s


@torch.no_grad()
def evaluate_batches(model, batches, sv_steps: int = SV_EVAL_STEPS, groups=None):
    """Open-loop metrics over an iterable of torch batches: MPP for everything, and CMP with
    the ego fixed to its ground truth vs MPP on the same samples (ego future fully valid). SV
    metrics over the first `sv_steps` steps. `groups`: a function batch -> [B] int (e.g. the
    scenario type) to also return metrics per group value ({value: metrics})."""
    model.eval()
    m = Metrics()
    per = {}
    for batch in batches:
        geo = geometry(batch)
        out = model(batch)
        ok = (batch["fut_valid"][:, 0] > 0).all(-1)
        gt = local_gt(batch, geo)[:, 0]
        cout = model(batch, gt) if ok.any() else None
        # What the monitor sees: CMP to 3 s (decode_cmp_chunks(6)); its logits pick the mode.
        mout = model(batch, gt, chunks=MONITOR_CHUNKS) if ok.any() else None
        sels = [(m, None)]
        if groups is not None:
            gv = groups(batch)
            for g in torch.unique(gv).tolist():
                sels.append((per.setdefault(int(g), Metrics()), gv == g))
        for mm, sel in sels:
            mm.update(out, batch, geo, select=sel, sv_steps=sv_steps)
            if cout is not None:
                cs = ok if sel is None else ok & sel
                if cs.any():
                    mm.update(cout, batch, geo, prefix="cmp_", cv=False, ego=False, select=cs, sv_steps=sv_steps)
                    mm.update(out, batch, geo, prefix="mppc_", cv=False, ego=False, select=cs, sv_steps=sv_steps)
                    mm.update(mout, batch, geo, prefix="mon_", cv=False, ego=False, select=cs, sv_steps=sv_steps)
    res = m.result()
    res["sv_steps"] = sv_steps
    if groups is not None:
        return res, {g: dict(v.result(), sv_steps=sv_steps) for g, v in sorted(per.items())}
    return res
