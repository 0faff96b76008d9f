"""Copy a training run's resumable state into the repository, so that a stopped run continues
on a fresh machine (tools/train/reproduce.sh seeds an empty $DATA/run from it):

    python -m vigil_train.snapshot --run $DATA/run --out tools/train/run

Writes OUT/last.pt (model, optimiser, schedule position, RNG: what `train.py --resume` needs),
OUT/best.pt (the best epoch's weights and metadata, no optimiser state: what export.py needs)
and OUT/metrics.json. Every absolute path in them is made machine-independent (`portable`).
"""

from __future__ import annotations

import argparse
import os
import shutil

import torch

from .export import portable


def sanitize(ck: dict) -> dict:
    ck = dict(ck)
    if "train_info" in ck:
        ck["train_info"] = portable(ck["train_info"])
    return ck


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", required=True, help="the trainer's --out directory")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    last = torch.load(os.path.join(a.run, "last.pt"), map_location="cpu", weights_only=False)
    torch.save(sanitize(last), os.path.join(a.out, "last.pt"))
    best = torch.load(os.path.join(a.run, "best.pt"), map_location="cpu", weights_only=False)
    best = {k: v for k, v in sanitize(best).items() if k not in ("opt", "rng")}
    torch.save(best, os.path.join(a.out, "best.pt"))
    shutil.copyfile(os.path.join(a.run, "metrics.json"), os.path.join(a.out, "metrics.json"))
    sizes = {f: os.path.getsize(os.path.join(a.out, f)) / 1e6 for f in ("last.pt", "best.pt", "metrics.json")}
    print(f"wrote {a.out}: epoch {last['epoch'] + 1} done (step {last['step']}), best epoch {best['epoch'] + 1}; "
          + ", ".join(f"{k} {v:.2f} MB" for k, v in sizes.items()))


if __name__ == "__main__":
    main()
