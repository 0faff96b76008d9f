"""Open-loop metrics of a checkpoint (or an exported model directory) on a shard directory,
printed as markdown tables: overall, and per scenario type (meta column 1; the names in the
simulator's order, `tools/sim/src/scenario.rs` `ScenarioType::ALL` = `sim_dataset.TYPES`).

    python -m vigil_train.evaluate --model config/model --data $DATA/val
    python -m vigil_train.evaluate --ckpt $DATA/run/best.pt --data $DATA/val --sv-steps 30

SV metrics are over the SV horizon (`--sv-steps`, default 30 = 3 s, the monitor's horizon and
the v2 model's SV horizon; the tables say which), ego metrics over the whole 8 s. minADE/minFDE
are over the K = 6 modes; "top-1" is the most confident mode; FDE is at the agent's last valid
step within the horizon; miss = minFDE > 2 m. "CMP" fixes the ego rollout to its ground truth
(samples whose ego future is fully valid) and compares the SV predictions with MPP on the same
samples. `nbr` columns: the SVs in the ego's neighbour list (the ones a v2 model decodes).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import json
import math
import time

import numpy as np
import torch

from . import loss as L
from .data import ShardDataset, to_torch
from .export import load_exported
from .model import VigilNet
from .sim_dataset import TYPES


def _f(v: dict, k: str) -> str:
    x = v.get(k, float("nan"))
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3f}"


def table(v: dict) -> str:
    h = v.get("sv_steps", L.SV_EVAL_STEPS) / 10.0
    f = lambda k: _f(v, k)  # noqa: E731
    rows = [
        f"SV horizon {h:g} s (steps 1..{v.get('sv_steps')}), ego horizon 8 s",
        "",
        "| metric | model | constant velocity |",
        "|---|---|---|",
        f"| SV minADE (K=6) @ {h:g} s, m | {f('sv_minade')} | {f('cv_sv_ade')} |",
        f"| SV minFDE (K=6) @ {h:g} s, m | {f('sv_minfde')} | {f('cv_sv_fde')} |",
        f"| SV miss rate @ 2 m (K=6) @ {h:g} s | {f('sv_miss2')} | {f('cv_sv_miss2')} |",
        f"| SV ADE / FDE top-1 @ {h:g} s, m | {f('sv_ade')} / {f('sv_fde')} | {f('cv_sv_ade')} / {f('cv_sv_fde')} |",
        f"| ego-neighbour SV minADE @ {h:g} s, m | {f('nb_sv_minade')} | {f('cv_nb_sv_ade')} |",
        f"| ego ADE (top-1) @ 8 s, m | {f('ego_ade')} | {f('cv_ego_ade')} |",
        f"| ego FDE (top-1) @ 8 s, m | {f('ego_fde')} | {f('cv_ego_fde')} |",
        f"| ego minADE (best mode, K=6) @ 8 s, m | {f('ego_minade')} | |",
        "",
        f"| SV @ {h:g} s, samples with a full ego future | CMP (ego = GT) | MPP |",
        "|---|---|---|",
        f"| SV ADE top-1, m | {f('cmp_sv_ade')} | {f('mppc_sv_ade')} |",
        f"| SV minADE (K=6), m | {f('cmp_sv_minade')} | {f('mppc_sv_minade')} |",
        f"| SV minFDE (K=6), m | {f('cmp_sv_minfde')} | {f('mppc_sv_minfde')} |",
        f"| ego-neighbour SV minADE (K=6), m | {f('cmp_nb_sv_minade')} | {f('mppc_nb_sv_minade')} |",
        f"| monitor's pick (CMP to 3 s, its top-1) ADE / FDE, m | {f('mon_sv_ade')} / {f('mon_sv_fde')} | |",
    ]
    return "\n".join(rows)


def type_table(per: dict, counts: dict) -> str:
    h = next(iter(per.values())).get("sv_steps", L.SV_EVAL_STEPS) / 10.0 if per else 3.0
    rows = [
        f"Per scenario type (SV metrics @ {h:g} s, ego @ 8 s):",
        "",
        f"| type | samples | SV minADE CMP | SV minADE MPP | SV minADE model | SV CV ADE | "
        f"ego ADE top-1 | ego FDE top-1 | ego minADE |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for t, v in per.items():
        name = TYPES[t] if 0 <= t < len(TYPES) else f"type {t}"
        rows.append(f"| {name} | {counts.get(t, 0)} | {_f(v, 'cmp_sv_minade')} | {_f(v, 'mppc_sv_minade')} | "
                    f"{_f(v, 'sv_minade')} | {_f(v, 'cv_sv_ade')} | {_f(v, 'ego_ade')} | {_f(v, 'ego_fde')} | "
                    f"{_f(v, 'ego_minade')} |")
    return "\n".join(rows)


def load_model(model_dir: str | None, ckpt: str | None) -> VigilNet:
    if model_dir:
        return load_exported(model_dir)
    ck = torch.load(ckpt, map_location="cpu", weights_only=False)
    st = ck.get("settings", {"sv_chunks": 16, "decode": "all"})
    model = VigilNet(st["sv_chunks"], st["decode"], st.get("monitor_chunks", 0))
    model.load_state_dict(ck["model"])
    return model


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--model", help="exported directory (model.safetensors + model.json)")
    g.add_argument("--ckpt", help="a train.py checkpoint")
    ap.add_argument("--data", required=True, nargs="+")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--limit", type=int)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--sv-steps", type=int, default=L.SV_EVAL_STEPS, help="SV horizon of the metrics, steps")
    ap.add_argument("--json", help="also write the metrics here")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    model = load_model(a.model, a.ckpt)
    model.set_fast(True).eval()
    ds = ShardDataset(a.data, in_ram=False)
    n = len(ds) if a.limit is None else min(a.limit, len(ds))
    types = ds.meta()[:n, 1].astype(np.int64)
    t0 = time.time()
    it = ({**to_torch(ds.batch(np.arange(i, min(i + a.batch, n)))),
           "_type": torch.from_numpy(types[i:min(i + a.batch, n)])} for i in range(0, n, a.batch))
    v, per = L.evaluate_batches(model, it, sv_steps=a.sv_steps, groups=lambda b: b["_type"])
    counts = {int(t): int(c) for t, c in zip(*np.unique(types, return_counts=True))}
    dt = time.time() - t0
    print(f"{n} samples from {', '.join(a.data)} ({dt:.0f} s); model settings {model.settings()}\n")
    print(table(v))
    print()
    print(type_table(per, counts))
    if a.json:
        clean = lambda d: {k: (None if isinstance(x, float) and math.isnan(x) else x) for k, x in d.items()}  # noqa: E731
        with open(a.json, "w") as f:
            json.dump({"all": clean(v), "per_type": {TYPES[t] if t < len(TYPES) else str(t): clean(x)
                                                      for t, x in per.items()}, "counts": counts}, f, indent=1)


if __name__ == "__main__":
    main()
