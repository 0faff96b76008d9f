"""Train the vigil network on dataset shards.

    python -m vigil_train.train --data /work/data/train --val /work/data/val \\
        --epochs 8 --batch 64 --out /work/data/run --seed 1

Per epoch: a tqdm bar over shuffled batches (loss parts, samples/s), validation (ego ADE/FDE
at the most confident mode, SV minADE/minFDE over K and miss rate at 2 m, the same for a
constant-velocity baseline, CMP-vs-MPP SV ADE with the ego fixed to its ground truth), a
checkpoint `epoch_XX.pt` (+ `last.pt`, `best.pt`) and one line in `metrics.json`.
Deterministic for a given seed and thread count.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")   # 2 shared cores: don't spin-wait

import argparse
import json
import math
import platform
import sys
import time

import numpy as np
import torch
from tqdm import tqdm

from . import loss as L
from .data import ShardDataset, to_torch
from .export import git_commit
from .model import VigilNet, geometry, param_count


def batches(ds: ShardDataset, order: np.ndarray, bs: int):
    for i in range(0, len(order), bs):
        yield to_torch(ds.batch(order[i:i + bs]))


def validate(model: VigilNet, ds: ShardDataset, bs: int, limit: int | None = None, progress=True) -> dict:
    n = len(ds) if limit is None else min(limit, len(ds))
    order = np.arange(n)
    it = batches(ds, order, bs)
    if progress:
        it = tqdm(it, total=math.ceil(n / bs), desc="  val", leave=False, dynamic_ncols=True)
    res = L.evaluate_batches(model, it)
    res["samples"] = n
    return res


def lr_at(step: int, total: int, base: float, warmup: int) -> float:
    if step < warmup:
        return base * (step + 1) / warmup
    x = min(1.0, (step - warmup) / max(1, total - warmup))
    return base * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * x)))


def score(v: dict) -> float:
    """Model selection: ego ADE + SV minADE (lower is better)."""
    return float(v.get("ego_ade", 1e9) + v.get("sv_minade", 1e9))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, nargs="+", help="training shard directories")
    ap.add_argument("--val", required=True, nargs="+", help="validation shard directories")
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--wd", type=float, default=1e-4)
    ap.add_argument("--warmup", type=int, default=300, help="warm-up steps")
    ap.add_argument("--clip", type=float, default=5.0, help="gradient norm clip")
    ap.add_argument("--rho", type=float, default=0.5, help="teacher-forced fraction of each batch")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--limit", type=int, help="use only the first N training samples")
    ap.add_argument("--val-limit", type=int, help="validate on the first N samples")
    ap.add_argument("--in-ram", choices=["auto", "yes", "no"], default="auto")
    ap.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    ap.add_argument("--reference", action="store_true", help="train on the (slow) reference path")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)

    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    np.random.seed(a.seed)
    torch.use_deterministic_algorithms(True, warn_only=True)
    os.makedirs(a.out, exist_ok=True)
    in_ram = {"auto": None, "yes": True, "no": False}[a.in_ram]

    t_load = time.time()
    train = ShardDataset(a.data, in_ram=in_ram, limit=a.limit)
    val = ShardDataset(a.val, in_ram=in_ram)
    meta = train.meta()
    print(f"train: {len(train)} samples from {len(train.paths)} shards ({train.bytes / 2**30:.2f} GiB, "
          f"{'RAM' if train.in_ram else 'memory-mapped'}), val: {len(val)}; loaded in {time.time() - t_load:.1f} s",
          flush=True)

    model = VigilNet().set_fast(not a.reference)
    opt = torch.optim.AdamW(model.parameters(), lr=a.lr, weight_decay=a.wd)
    steps_per_epoch = math.ceil(len(train) / a.batch)
    total_steps = steps_per_epoch * a.epochs
    info = {
        "samples": len(train), "epochs": a.epochs, "seed": a.seed, "batch": a.batch, "lr": a.lr,
        "weight_decay": a.wd, "rho": a.rho, "threads": a.threads, "data": a.data, "val_data": a.val,
        "scenario_seeds": [int(meta[:, 0].min()), int(meta[:, 0].max())] if len(meta) else [],
        "val_samples": len(val), "commit": git_commit(), "torch": torch.__version__,
        "python": platform.python_version(), "params": param_count(model),
        "loss": {"alpha_conf": L.ALPHA_CONF, "alpha_obs": L.ALPHA_OBS, "soft_a": L.SOFT_A},
    }
    start_epoch, step, best, history = 0, 0, math.inf, []
    last = os.path.join(a.out, "last.pt")
    if a.resume and os.path.exists(last):
        ck = torch.load(last, map_location="cpu", weights_only=False)
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["opt"])
        start_epoch, step, best, history = ck["epoch"] + 1, ck["step"], ck.get("best", math.inf), ck.get("history", [])
        print(f"resumed from {last} (epoch {ck['epoch']})", flush=True)
    print(f"model: {param_count(model)} parameters; {steps_per_epoch} steps/epoch of {a.batch}", flush=True)

    t_train = time.time()
    for epoch in range(start_epoch, a.epochs):
        model.train()
        order = np.random.default_rng([a.seed, epoch]).permutation(len(train))
        gen = torch.Generator().manual_seed(a.seed * 1000 + epoch)
        sums, count, seen = {}, 0, 0
        t0 = time.time()
        bar = tqdm(batches(train, order, a.batch), total=steps_per_epoch, desc=f"epoch {epoch + 1}/{a.epochs}",
                   disable=a.no_progress, dynamic_ncols=True, mininterval=5.0)
        for batch in bar:
            for gr in opt.param_groups:
                gr["lr"] = lr_at(step, total_steps, a.lr, a.warmup)
            geo = geometry(batch)
            fixed = L.teacher_mask(batch, a.rho, gen)
            ego = L.local_gt(batch, geo)[:, 0]
            out = model(batch, ego, fixed)
            total, parts = L.loss(out, batch, geo, fixed)
            if not torch.isfinite(total):
                print(f"non-finite loss at step {step}: {parts}; batch skipped", flush=True)
                opt.zero_grad(set_to_none=True)
                step += 1
                continue
            opt.zero_grad(set_to_none=True)
            total.backward()
            gn = torch.nn.utils.clip_grad_norm_(model.parameters(), a.clip)
            opt.step()
            step += 1
            n = batch["agent_mask"].shape[0]
            seen += n
            count += 1
            for k, v in parts.items():
                sums[k] = sums.get(k, 0.0) + v
            sums["grad_norm"] = sums.get("grad_norm", 0.0) + float(gn)
            if count % 10 == 0 or count == 1:
                bar.set_postfix(loss=f"{parts['loss']:.3f}", reg=f"{parts['reg_star']:.2f}",
                                conf=f"{parts['conf']:.3f}", obs=f"{parts['obs']:.2f}",
                                sps=f"{seen / (time.time() - t0):.1f}")
            if a.no_progress and count % 100 == 0:
                print(f"epoch {epoch + 1} step {count}/{steps_per_epoch} loss {sums['loss'] / count:.4f} "
                      f"{seen / (time.time() - t0):.1f} samples/s", flush=True)
        train_time = time.time() - t0
        tr = {k: v / max(count, 1) for k, v in sums.items()}
        tv = time.time()
        v = validate(model, val, a.batch, a.val_limit, progress=not a.no_progress)
        val_time = time.time() - tv
        rec = {"epoch": epoch + 1, "step": step, "train": tr, "val": v, "train_time_s": train_time,
               "val_time_s": val_time, "samples_per_s": seen / max(train_time, 1e-9),
               "lr": opt.param_groups[0]["lr"]}
        history.append(rec)
        sc = score(v)
        is_best = sc < best
        best = min(best, sc)
        info["wall_time_s"] = sum(h["train_time_s"] + h["val_time_s"] for h in history)
        info["samples_per_s"] = rec["samples_per_s"]
        ck = {"model": model.state_dict(), "opt": opt.state_dict(), "epoch": epoch, "step": step,
              "val": v, "train_info": dict(info, epochs_done=epoch + 1), "best": best, "history": history}
        torch.save(ck, os.path.join(a.out, f"epoch_{epoch + 1:02d}.pt"))
        torch.save(ck, last)
        if is_best:
            torch.save(ck, os.path.join(a.out, "best.pt"))
        with open(os.path.join(a.out, "metrics.json"), "w") as f:
            json.dump(history, f, indent=1)
        print(f"epoch {epoch + 1}: train loss {tr.get('loss', float('nan')):.4f} ({rec['samples_per_s']:.1f} samples/s, "
              f"{train_time:.0f} s) | val ego ADE/FDE {v['ego_ade']:.2f}/{v['ego_fde']:.2f} (CV {v['cv_ego_ade']:.2f}/"
              f"{v['cv_ego_fde']:.2f}) | SV minADE/minFDE {v['sv_minade']:.2f}/{v['sv_minfde']:.2f} miss@2m "
              f"{v['sv_miss2']:.3f} (CV {v['cv_sv_ade']:.2f}/{v['cv_sv_fde']:.2f} miss {v['cv_sv_miss2']:.3f}) | "
              f"SV ADE CMP {v.get('cmp_sv_ade', float('nan')):.2f} vs MPP {v.get('mppc_sv_ade', float('nan')):.2f}"
              f"{' *' if is_best else ''}", flush=True)
    print(f"done in {time.time() - t_train:.0f} s; best score {best:.3f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
