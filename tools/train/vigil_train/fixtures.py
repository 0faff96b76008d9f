"""Parity fixtures for the Rust inference (services/model/tests/).

For F samples: every ModelInput field (dataset names and dtypes, leading dim F), the CMP ego
rollout used (`ego_rollout` [F,80,2], ego frame σ_0, row t = step t+1), and the reference outputs
of the model in eval mode, f32:
  features   [F,33,7,64]   snapshot layout: [i][0] = node feature, [i][1+k] = mode feature k
  mpp_loc    [F,33,6,80,2] mpp_scale [F,33,6,80,2] mpp_logits [F,33,6]
  cmp_loc    [F,33,6,80,2] cmp_scale [F,33,6,80,2] cmp_logits [F,33,6]
  cmp6_loc   [F,33,6,80,2] cmp6_scale [F,33,6,80,2] cmp6_logits [F,33,6]   (with --cmp6: CMP
             limited to the monitor's 6 chunks, Rust `decode_cmp_chunks(…, 6, …)`; for a v3
             model its logits are the monitor logits)
Outputs are in agent frames (MODEL.md "Outputs"). Rows of invalid agents (agent_mask = 0) are
what the spec computes for them but carry no meaning; compare valid rows.

    python -m vigil_train.fixtures --model config/model --out services/model/tests/fixtures/parity.safetensors [--data DIR]
"""

from __future__ import annotations

import argparse
import os

import numpy as np
import torch
from safetensors.numpy import save_file

from . import synth
from .caps import HORIZON, INPUT_FIELDS
from .data import ShardDataset, to_torch
from .export import load_exported

# Synthetic sample indices (seed FIXTURE_SEED) chosen for coverage; see pick_synthetic().
FIXTURE_SEED = 20260


def cmp_rollout(inp: dict, fut_xy: np.ndarray | None, rng: np.random.Generator) -> np.ndarray:
    """A plausible fixed ego plan in σ_0 that differs from what MPP decodes: the ground truth
    (or constant velocity) plus a lane change to the left of 3.5 m over 1–5 s and a speed
    change."""
    p = inp["agent_xy"][0, -1]
    yaw = float(inp["agent_yaw"][0])
    c, s = np.cos(yaw), np.sin(yaw)
    t = np.arange(1, HORIZON + 1) * 0.1
    if fut_xy is not None:
        d = fut_xy[0] - p
        base = np.stack((c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]), -1)
    else:
        v = (inp["agent_xy"][0, -1] - inp["agent_xy"][0, -2]) / 0.1
        speed = float(np.hypot(*v))
        base = np.stack((speed * t, 0 * t), -1)
    side = float(rng.choice([-1.0, 1.0]))
    x = np.clip((t - 1.0) / 4.0, 0, 1)
    lat = side * 3.5 * x * x * (3 - 2 * x)
    stretch = 1.0 + float(rng.uniform(-0.15, 0.15)) * t / 8.0
    y = np.stack((base[:, 0] * stretch, base[:, 1] + lat), -1)
    return y.astype(np.float32)


def _tags(inp, meta) -> set:
    na = int(inp["num_agents"])
    tags = set()
    if na == 33:
        tags.add("full")
    if synth.SCENARIO_TYPES[meta[1]] == "intersection" and inp["num_obstacles"] > 0 and inp["agent_attr"][:na, 3].sum() > 0:
        tags.add("intersection_obs")
    v = inp["agent_valid"][:na]
    if (v[:, -2] == 0).any() and (v.sum(1) < 21).sum() >= 2:
        tags.add("partial")
    if ((inp["aa_index"][:na] < 0).all(1)).any():
        tags.add("isolated")
    return tags


def pick_synthetic(count: int, tries: int = 3000):
    """Synthetic samples that cover, in order: a full scene (33 slots), an intersection with
    obstacles and pedestrians, partial histories (including d = 0) with no lanes, route or
    obstacles, an agent without neighbours; then any."""
    wants = ["full", "intersection_obs", "partial", "isolated"]
    # the "partial" sample is also stripped of its map and obstacles (empty attentions)
    strip = {"partial"}
    cache, chosen, used = {}, [], set()

    def sample(i):
        if i not in cache:
            cache[i] = synth.make_sample(FIXTURE_SEED, i)
        return cache[i]

    for want in wants:
        if len(chosen) == count:
            break
        for i in range(tries):
            if i in used:
                continue
            inp, tgt, meta = sample(i)
            if want in _tags(inp, meta):
                if want in strip:
                    inp, tgt, meta = synth.make_sample(FIXTURE_SEED, i, edit=synth.strip_map)
                chosen.append((inp, tgt, meta))
                used.add(i)
                break
    i = 0
    while len(chosen) < count:
        if i not in used:
            chosen.append(sample(i))
            used.add(i)
        i += 1
    return chosen


@torch.no_grad()
def reference(model, inps: list[dict], ego_rollout: np.ndarray, cmp6: bool = False) -> dict:
    model.eval()
    batch = {k: np.stack([x[k] for x in inps]) for k in inps[0]}
    tb = to_torch(batch)
    ego = torch.from_numpy(ego_rollout)
    mloc, mscale, mlog, feats = model(tb, return_features=True)
    cloc, cscale, clog = model(tb, ego)
    f32 = lambda t: t.detach().to(torch.float32).numpy()  # noqa: E731
    out = {"features": f32(feats), "mpp_loc": f32(mloc), "mpp_scale": f32(mscale), "mpp_logits": f32(mlog),
           "cmp_loc": f32(cloc), "cmp_scale": f32(cscale), "cmp_logits": f32(clog)}
    if cmp6:
        l6, s6, g6 = model.cmp_chunks(tb, ego, 6)
        out.update({"cmp6_loc": f32(l6), "cmp6_scale": f32(s6), "cmp6_logits": f32(g6)})
    return out


def write(model, samples, out: str, seed: int = 0, cmp6: bool = False) -> dict:
    """samples: [(input dict, target dict or None)]"""
    rng = np.random.default_rng(seed)
    inps = [s[0] for s in samples]
    ego_rollout = np.stack([cmp_rollout(s[0], None if s[1] is None else s[1]["fut_xy"], rng) for s in samples])
    tensors = {}
    for name, (dtype, shape) in INPUT_FIELDS.items():
        tensors[name] = np.ascontiguousarray(np.stack([x[name] for x in inps]).astype(dtype).reshape(len(inps), *shape))
    tensors["ego_rollout"] = ego_rollout
    tensors.update(reference(model, [{k: x[k] for k in INPUT_FIELDS} for x in inps], ego_rollout, cmp6))
    tensors = {k: np.ascontiguousarray(v) for k, v in tensors.items()}
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    save_file(tensors, out)
    return tensors


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True, help="exported model directory (model.safetensors + model.json)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--data", help="shard directory to take samples from (default: synthetic scenes)")
    ap.add_argument("--count", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cmp6", action="store_true",
                    help="also CMP limited to 6 chunks (default for a model with monitor_chunks)")
    ap.add_argument("--decode-neighbours", type=int,
                    help="override the model's decode_neighbours (a fixture for that setting on the same weights)")
    a = ap.parse_args()
    torch.set_num_threads(2)
    model = load_exported(a.model)
    if a.decode_neighbours is not None:
        model.decode_neighbours = a.decode_neighbours
    if a.data:
        ds = ShardDataset(a.data, in_ram=False)
        meta = ds.meta()
        # spread over the file, prefer busy scenes
        rng = np.random.default_rng(a.seed)
        cand = rng.choice(len(ds), size=min(len(ds), 200), replace=False)
        b = ds.batch(cand)
        order = np.argsort(-b["num_agents"].astype(int), kind="stable")
        pick = [order[0]] + list(order[len(order) // 2: len(order) // 2 + a.count - 1])
        samples = []
        for j in pick[: a.count]:
            inp = {k: b[k][j] for k in INPUT_FIELDS}
            tgt = {"fut_xy": b["fut_xy"][j], "fut_valid": b["fut_valid"][j]}
            samples.append((inp, tgt))
        src = f"{a.data} samples (meta {[meta[cand[j]].tolist() for j in pick[:a.count]]})"
    else:
        samples = [(s[0], s[1]) for s in pick_synthetic(a.count)]
        src = f"synthetic scenes (vigil_train.synth seed {FIXTURE_SEED})"
    t = write(model, samples, a.out, a.seed, a.cmp6 or model.monitor_chunks > 0)
    size = os.path.getsize(a.out)
    print(f"wrote {a.out}: {len(samples)} samples from {src}, {len(t)} tensors, {size / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
