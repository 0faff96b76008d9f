"""Open-loop metrics of a checkpoint (or an exported model directory) on a shard directory,
printed as a markdown table.

    python -m vigil_train.evaluate --model config/model --data /work/data/val
    python -m vigil_train.evaluate --ckpt /work/data/run/best.pt --data /work/data/val

minADE/minFDE are over the K = 6 modes (each the minimum over modes of that mode's ADE / FDE);
"top-1" is the most confident mode; FDE is at the agent's last valid step; miss = minFDE > 2 m.
CMP rows fix the ego rollout to its ground truth (samples whose ego future is fully valid) and
compare the SV predictions with MPP on the same samples.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import json
import math
import time

import torch

from .data import ShardDataset
from .export import load_exported
from .model import VigilNet
from .train import validate


def table(v: dict) -> str:
    f = lambda k: f"{v.get(k, float('nan')):.3f}"  # noqa: E731
    rows = [
        "| metric | model | constant velocity |",
        "|---|---|---|",
        f"| SV minADE (K=6), m | {f('sv_minade')} | {f('cv_sv_ade')} |",
        f"| SV minFDE (K=6), m | {f('sv_minfde')} | {f('cv_sv_fde')} |",
        f"| SV miss rate @ 2 m (K=6) | {f('sv_miss2')} | {f('cv_sv_miss2')} |",
        f"| SV ADE / FDE top-1, m | {f('sv_ade')} / {f('sv_fde')} | {f('cv_sv_ade')} / {f('cv_sv_fde')} |",
        f"| ego ADE (top-1), m | {f('ego_ade')} | {f('cv_ego_ade')} |",
        f"| ego FDE (top-1), m | {f('ego_fde')} | {f('cv_ego_fde')} |",
        f"| ego minADE (K=6), m | {f('ego_minade')} | |",
        "",
        "| SV, samples with a full ego future | CMP (ego = GT) | MPP |",
        "|---|---|---|",
        f"| SV ADE top-1, m | {f('cmp_sv_ade')} | {f('mppc_sv_ade')} |",
        f"| SV FDE top-1, m | {f('cmp_sv_fde')} | {f('mppc_sv_fde')} |",
        f"| SV minADE (K=6), m | {f('cmp_sv_minade')} | {f('mppc_sv_minade')} |",
        f"| SV minFDE (K=6), m | {f('cmp_sv_minfde')} | {f('mppc_sv_minfde')} |",
    ]
    return "\n".join(rows)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--model", help="exported directory (model.safetensors + model.json)")
    g.add_argument("--ckpt", help="a train.py checkpoint")
    ap.add_argument("--data", required=True, nargs="+")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--limit", type=int)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", help="also write the metrics here")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    if a.model:
        model = load_exported(a.model)
    else:
        model = VigilNet()
        model.load_state_dict(torch.load(a.ckpt, map_location="cpu", weights_only=False)["model"])
    model.set_fast(True).eval()
    ds = ShardDataset(a.data, in_ram=False)
    t0 = time.time()
    v = validate(model, ds, a.batch, a.limit)
    dt = time.time() - t0
    print(f"{v['samples']} samples from {', '.join(a.data)} ({dt:.0f} s)\n")
    print(table(v))
    if a.json:
        with open(a.json, "w") as f:
            json.dump({k: (None if isinstance(x, float) and math.isnan(x) else x) for k, x in v.items()}, f, indent=1)


if __name__ == "__main__":
    main()
