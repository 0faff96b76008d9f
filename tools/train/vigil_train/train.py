"""Train the vigil network on dataset shards.

    python -m vigil_train.train --data $DATA/train --val $DATA/val \\
        --version v3 --epochs 8 --out $DATA/run --seed 1
    # data-parallel, 2 processes × 1 thread (gloo); the same command line under torchrun:
    torchrun --standalone --nproc_per_node 2 -m vigil_train.train --data … --out …

`--version v3` (the default) trains the v3 model of MODEL.md (only the ego's neighbours
decoded, over the whole horizon; the SV confidence also trained at the monitor's 3 s; the v3
objective); `--version v2` the v2 model (SV horizon 3 s), `--version v1` the v1 model and
objective as before. The individual settings (`--sv-chunks`, `--decode`, `--monitor-chunks`,
`--objective`) override the version's. The feature rules of the shards (recorded by `vigil
dataset --features`) go into the checkpoint and model.json (`--features` for shards that do
not record them).

Per epoch: a progress bar over shuffled batches (loss parts, samples/s), validation (ego
ADE/FDE at the most confident mode, SV minADE/minFDE over K and miss rate at 2 m over the first
3 s, the same for a constant-velocity baseline, CMP-vs-MPP SV ADE with the ego fixed to its
ground truth), a checkpoint `epoch_XX.pt` (+ `last.pt`, `best.pt`) and one line in
`metrics.json`. `--resume` continues a stopped run from its last finished epoch (model,
optimiser, schedule position, RNG state), also on another machine. Deterministic for a given
seed, thread count and process count.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")   # 2 shared cores: don't spin-wait

import argparse
import json
import math
import platform
import queue
import sys
import threading
import time

import numpy as np
import torch
import torch.distributed as dist
from tqdm import tqdm

from . import loss as L
from .caps import CHUNKS, K_AA
from .data import ShardDataset, to_torch
from .export import git_commit, portable
from .model import VigilNet, compile_edge_attention, geometry, param_count

VERSIONS = {
    "v1": {"sv_chunks": CHUNKS, "decode": "all", "objective": "v1"},
    "v2": {"sv_chunks": 6, "decode": "ego_neighbours", "objective": "v2"},
    "v3": {"sv_chunks": CHUNKS, "decode": "ego_neighbours", "objective": "v3", "monitor_chunks": 6},
}
MONITOR_CHUNKS = L.MONITOR_CHUNKS   # the monitor decodes CMP to 3 s; validation does too


def batches(ds: ShardDataset, order: np.ndarray, bs: int):
    for i in range(0, len(order), bs):
        yield to_torch(ds.batch(order[i:i + bs]))


def prefetch(it, depth: int = 2):
    """Run the iterator `it` in a background thread, `depth` items ahead (data loading off the
    training loop's critical path: NumPy gathers release the GIL)."""
    q: queue.Queue = queue.Queue(maxsize=depth)
    done = object()

    def work():
        try:
            for x in it:
                q.put(x)
        except BaseException as e:  # noqa: BLE001 - handed to the consumer
            q.put(e)
        q.put(done)

    threading.Thread(target=work, daemon=True).start()
    while True:
        x = q.get()
        if x is done:
            return
        if isinstance(x, BaseException):
            raise x
        yield x


class Dist:
    """torch.distributed when started by torchrun (WORLD_SIZE > 1), else a single process."""

    def __init__(self):
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        if self.world > 1:
            dist.init_process_group("gloo")

    @property
    def main(self) -> bool:
        return self.rank == 0

    def mean_grads(self, params) -> None:
        """Average the gradients over the processes (one flat all-reduce)."""
        if self.world == 1:
            return
        gs = [p.grad if p.grad is not None else torch.zeros_like(p) for p in params]
        flat = torch.cat([g.reshape(-1) for g in gs])
        dist.all_reduce(flat)
        flat /= self.world
        o = 0
        for p, g in zip(params, gs):
            n = g.numel()
            p.grad = flat[o:o + n].view_as(p)
            o += n

    def sum_dict(self, d: dict) -> dict:
        if self.world == 1:
            return d
        out = [None] * self.world
        dist.all_gather_object(out, d)
        tot = {}
        for x in out:
            for k, (a, c) in x.items():
                ta, tc = tot.get(k, (0.0, 0.0))
                tot[k] = (ta + a, tc + c)
        return tot

    def barrier(self):
        if self.world > 1:
            dist.barrier()

    def close(self):
        if self.world > 1:
            dist.destroy_process_group()


def validate(model: VigilNet, ds: ShardDataset, bs: int, limit: int | None = None, progress=True,
             dd: Dist | None = None, sv_steps: int = L.SV_EVAL_STEPS) -> dict:
    n = len(ds) if limit is None else min(limit, len(ds))
    order = np.arange(n)
    if dd is not None and dd.world > 1:
        order = order[dd.rank::dd.world]
    it = batches(ds, order, bs)
    if progress:
        it = tqdm(it, total=math.ceil(len(order) / bs), desc="  val", leave=False, dynamic_ncols=True)
    m = L.Metrics()
    _eval_into(model, it, m, sv_steps)
    sums = dd.sum_dict(m.s) if dd is not None else m.s
    m.s = sums
    res = m.result()
    res["samples"] = n
    res["sv_steps"] = sv_steps
    return res


@torch.no_grad()
def _eval_into(model, it, m: "L.Metrics", sv_steps: int):
    model.eval()
    for batch in it:
        geo = geometry(batch)
        out = model(batch)
        m.update(out, batch, geo, sv_steps=sv_steps)
        ok = (batch["fut_valid"][:, 0] > 0).all(-1)
        if ok.any():
            gt = L.local_gt(batch, geo)[:, 0]
            cout = model(batch, gt)
            m.update(cout, batch, geo, prefix="cmp_", cv=False, ego=False, select=ok, sv_steps=sv_steps)
            m.update(out, batch, geo, prefix="mppc_", cv=False, ego=False, select=ok, sv_steps=sv_steps)
            # What the monitor sees: CMP to 3 s, its logits pick the mode (mon_sv_ade / _fde).
            mout = model(batch, gt, chunks=MONITOR_CHUNKS)
            m.update(mout, batch, geo, prefix="mon_", cv=False, ego=False, select=ok, sv_steps=sv_steps)


def resolve_features(train: ShardDataset, val: ShardDataset, given: str | None) -> str:
    """The feature rules the model is trained on: what the shards record (train and val must
    agree), `given` for shards that do not record them, else v1 (every shard written before
    the rules were recorded was meant for the v1 model). A model must be served with them."""
    rec = {r for r in (train.features, val.features) if r is not None}
    if len(rec) > 1:
        raise SystemExit(f"train shards have feature rules {train.features}, val shards {val.features}")
    if rec and given is not None and given not in rec:
        raise SystemExit(f"--features {given}, but the shards record {rec.pop()}")
    return rec.pop() if rec else (given or "v1")


def lr_at(step: int, total: int, base: float, warmup: int) -> float:
    """Linear warm-up, then cosine from `base` to 5 % of it at step `total` (the planned end)."""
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
    ap.add_argument("--version", choices=sorted(VERSIONS), default="v3")
    ap.add_argument("--sv-chunks", type=int, help="SV chunks decoded (v1 16, v2 6)")
    ap.add_argument("--decode", choices=["all", "ego_neighbours"], help="decoded SV set")
    ap.add_argument("--monitor-chunks", type=int, help="v3: chunks of the monitor's horizon (6)")
    ap.add_argument("--decode-neighbours", type=int,
                    help="ego_neighbours: decode only the first N of the ego's ranked neighbours (1..8; default 8)")
    ap.add_argument("--objective", choices=["v1", "v2", "v3"], help="loss (MODEL.md Loss / Loss v2 / v3)")
    ap.add_argument("--features", choices=["v1", "v2"],
                    help="feature rules of shards that do not record them (default: what they record, else v1)")
    ap.add_argument("--ego-weight", type=float, default=1.0, help="v2: weight of the ego's terms")
    ap.add_argument("--ego-soft-a", type=float, default=L.EGO_SOFT_A,
                    help="v2: ego confidence labels softmax(-a·ADE), a per metre")
    ap.add_argument("--epochs", type=int, default=8, help="epochs planned (the cosine anneals over them)")
    ap.add_argument("--batch", type=int, default=64, help="global batch (split over processes)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--wd", type=float, default=1e-4)
    ap.add_argument("--warmup", type=int, default=300, help="warm-up steps")
    ap.add_argument("--clip", type=float, default=5.0, help="gradient norm clip")
    ap.add_argument("--rho", type=float, default=0.5, help="teacher-forced fraction of each batch")
    ap.add_argument("--threads", type=int, help="threads per process (default: 2 / processes)")
    ap.add_argument("--limit", type=int, help="use only the first N training samples")
    ap.add_argument("--val-limit", type=int, help="validate on the first N samples")
    ap.add_argument("--in-ram", choices=["auto", "yes", "no"], default="auto")
    ap.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    ap.add_argument("--patience", type=int, help="stop after this many epochs without a better score")
    ap.add_argument("--max-steps", type=int, help="stop each epoch after N steps (throughput runs)")
    ap.add_argument("--max-epochs-now", type=int, help="stop after this many epochs of this invocation "
                    "(the schedule still plans --epochs; continue with --resume)")
    ap.add_argument("--no-val", action="store_true", help="skip validation (throughput runs)")
    ap.add_argument("--reference", action="store_true", help="train on the (slow) reference path")
    ap.add_argument("--compile", action="store_true",
                    help="torch.compile the edge-attention core (≈ 1–3 min of compilation per process)")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    cfg = dict(VERSIONS[a.version])
    cfg.setdefault("monitor_chunks", 0)
    cfg.setdefault("decode_neighbours", K_AA)
    for k in ("sv_chunks", "decode", "objective", "monitor_chunks", "decode_neighbours"):
        if getattr(a, k) is not None:
            cfg[k] = getattr(a, k)

    dd = Dist()
    threads = a.threads or max(1, 2 // dd.world)
    torch.set_num_threads(threads)
    torch.manual_seed(a.seed)
    np.random.seed(a.seed)
    torch.use_deterministic_algorithms(True, warn_only=True)
    os.makedirs(a.out, exist_ok=True)
    in_ram = {"auto": None, "yes": True, "no": False}[a.in_ram]
    say = print if dd.main else (lambda *x, **k: None)
    progress = dd.main and not a.no_progress

    t_load = time.time()
    train = ShardDataset(a.data, in_ram=in_ram, limit=a.limit)
    val = ShardDataset(a.val, in_ram=in_ram)
    meta = train.meta()
    features = resolve_features(train, val, a.features)
    say(f"train: {len(train)} samples from {len(train.paths)} shards ({train.bytes / 2**30:.2f} GiB, "
        f"{'RAM' if train.in_ram else 'memory-mapped'}), val: {len(val)}; loaded in {time.time() - t_load:.1f} s",
        flush=True)

    if cfg["objective"] == "v3" and cfg["monitor_chunks"] <= 0:
        raise SystemExit("objective v3 needs --monitor-chunks > 0")
    model = VigilNet(cfg["sv_chunks"], cfg["decode"], cfg["monitor_chunks"],
                     cfg["decode_neighbours"]).set_fast(not a.reference)
    if a.compile:
        compile_edge_attention(True)
    params = list(model.parameters())
    opt = torch.optim.AdamW(params, lr=a.lr, weight_decay=a.wd)
    steps_per_epoch = math.ceil(len(train) / a.batch)
    total_steps = steps_per_epoch * a.epochs
    info = {
        "version": a.version, "settings": model.settings(), "objective": cfg["objective"],
        "features": features,
        "samples": len(train), "epochs": a.epochs, "seed": a.seed, "batch": a.batch, "lr": a.lr,
        "weight_decay": a.wd, "rho": a.rho, "threads": threads, "processes": dd.world,
        "data": portable(a.data), "val_data": portable(a.val),   # no absolute path of this machine
        "scenario_seeds": [int(meta[:, 0].min()), int(meta[:, 0].max())] if len(meta) else [],
        "val_samples": len(val), "compiled": a.compile, "commit": git_commit(), "torch": torch.__version__,
        "python": platform.python_version(), "params": param_count(model),
        "loss": {"alpha_conf": L.ALPHA_CONF, "alpha_obs": L.ALPHA_OBS, "soft_a": L.SOFT_A,
                 "ego_weight": a.ego_weight, "ego_soft_a": a.ego_soft_a},
    }
    start_epoch, step, best, history, stale = 0, 0, math.inf, [], 0
    last = os.path.join(a.out, "last.pt")
    if a.resume and os.path.exists(last):
        ck = torch.load(last, map_location="cpu", weights_only=False)
        if ck.get("settings", {"sv_chunks": CHUNKS, "decode": "all"}) != model.settings():
            raise SystemExit(f"{last}: model settings {ck.get('settings')} differ from {model.settings()}")
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["opt"])
        start_epoch, step, best, history = ck["epoch"] + 1, ck["step"], ck.get("best", math.inf), ck.get("history", [])
        stale = ck.get("stale", 0)
        if "rng" in ck:
            torch.set_rng_state(ck["rng"]["torch"])
            np.random.set_state(ck["rng"]["numpy"])
        planned = ck.get("train_info", {}).get("epochs")
        say(f"resumed from {last} (epoch {ck['epoch'] + 1} done, step {step}"
            f"{'' if planned in (None, a.epochs) else f'; schedule re-planned from {planned} to {a.epochs} epochs'})",
            flush=True)
    say(f"model: {cfg}, features {features}, {param_count(model)} parameters; {steps_per_epoch} steps/epoch of {a.batch} "
        f"({dd.world} process(es) × {threads} thread(s))", flush=True)

    t_train = time.time()
    end_epoch = a.epochs if a.max_epochs_now is None else min(a.epochs, start_epoch + a.max_epochs_now)
    for epoch in range(start_epoch, end_epoch):
        model.train()
        order = np.random.default_rng([a.seed, epoch]).permutation(len(train))
        n_steps = steps_per_epoch if a.max_steps is None else min(steps_per_epoch, a.max_steps)
        # this process's share of each global batch
        local = [order[i * a.batch:(i + 1) * a.batch][dd.rank::dd.world] for i in range(n_steps)]
        gen = torch.Generator().manual_seed(a.seed * 1000 + epoch * 10 + dd.rank)
        sums, count, seen = {}, 0, 0
        t0 = time.time()
        t_warm, seen_warm = None, 0     # steady state: from the 3rd step on (after compilation)
        it = prefetch(to_torch(train.batch(ix)) for ix in local)
        bar = tqdm(it, total=n_steps, desc=f"epoch {epoch + 1}/{a.epochs}", disable=not progress,
                   dynamic_ncols=True, mininterval=5.0)
        for batch in bar:
            for gr in opt.param_groups:
                gr["lr"] = lr_at(step, total_steps, a.lr, a.warmup)
            geo = geometry(batch)
            fixed = L.teacher_mask(batch, a.rho, gen)
            ego = L.local_gt(batch, geo)[:, 0]
            out = model(batch, ego, fixed, monitor=cfg["objective"] == "v3")
            total, parts = L.loss(out, batch, geo, fixed, objective=cfg["objective"], sv_steps=model.sv_steps,
                                  decoded=model.decoded(batch), ego_weight=a.ego_weight,
                                  ego_soft_a=a.ego_soft_a, monitor_steps=5 * model.monitor_chunks)
            opt.zero_grad(set_to_none=True)
            finite = torch.isfinite(total)
            if finite:
                total.backward()
            ok = torch.tensor([1.0 if finite else 0.0])
            if dd.world > 1:
                dist.all_reduce(ok, op=dist.ReduceOp.MIN)
            if ok.item() < 1.0:
                say(f"non-finite loss at step {step}: {parts}; batch skipped", flush=True)
                step += 1
                continue
            dd.mean_grads(params)
            gn = torch.nn.utils.clip_grad_norm_(params, a.clip)
            opt.step()
            step += 1
            seen += batch["agent_mask"].shape[0] * dd.world
            count += 1
            if count == 2:
                t_warm, seen_warm = time.time(), seen
            for k, v in parts.items():
                sums[k] = sums.get(k, 0.0) + v
            sums["grad_norm"] = sums.get("grad_norm", 0.0) + float(gn)
            if count % 10 == 0 or count == 1:
                bar.set_postfix(loss=f"{parts['loss']:.3f}", reg=f"{parts['reg_star']:.2f}",
                                conf=f"{parts['conf']:.3f}", obs=f"{parts['obs']:.2f}",
                                sps=f"{seen / (time.time() - t0):.1f}")
            if dd.main and a.no_progress and count % 100 == 0:
                print(f"epoch {epoch + 1} step {count}/{n_steps} loss {sums['loss'] / count:.4f} "
                      f"{seen / (time.time() - t0):.1f} samples/s", flush=True)
        train_time = time.time() - t0
        steady = ((seen - seen_warm) / max(time.time() - t_warm, 1e-9)) if t_warm is not None and count > 2 \
            else seen / max(train_time, 1e-9)
        tr = {k: v / max(count, 1) for k, v in sums.items()}
        tv = time.time()
        v = {} if a.no_val else validate(model, val, a.batch, a.val_limit, progress=progress, dd=dd)
        val_time = time.time() - tv
        rec = {"epoch": epoch + 1, "step": step, "train": tr, "val": v, "train_time_s": train_time,
               "val_time_s": val_time, "samples_per_s": steady,
               "samples_per_s_incl_warmup": seen / max(train_time, 1e-9),
               "lr": opt.param_groups[0]["lr"], "processes": dd.world, "threads": threads}
        history.append(rec)
        sc = score(v)
        is_best = sc < best
        stale = 0 if is_best else stale + 1
        best = min(best, sc)
        info["wall_time_s"] = sum(h["train_time_s"] + h["val_time_s"] for h in history)
        info["samples_per_s"] = rec["samples_per_s"]
        info["samples_per_s_epochs"] = [round(h["samples_per_s"], 1) for h in history]
        if dd.main:
            ck = {"model": model.state_dict(), "opt": opt.state_dict(), "epoch": epoch, "step": step,
                  "val": v, "train_info": dict(info, epochs_done=epoch + 1), "best": best, "history": history,
                  "settings": model.settings(), "features": features, "stale": stale,
                  "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state()}}
            torch.save(ck, os.path.join(a.out, f"epoch_{epoch + 1:02d}.pt"))
            torch.save(ck, last + ".tmp")
            os.replace(last + ".tmp", last)
            if is_best:
                torch.save(ck, os.path.join(a.out, "best.pt"))
            with open(os.path.join(a.out, "metrics.json"), "w") as f:
                json.dump(history, f, indent=1)
            g = lambda k: v.get(k, float("nan"))  # noqa: E731
            print(f"epoch {epoch + 1}: train loss {tr.get('loss', float('nan')):.4f} ({rec['samples_per_s']:.1f} samples/s "
                  f"steady, {rec['samples_per_s_incl_warmup']:.1f} incl. warm-up, {train_time:.0f} s) | val ego ADE/FDE {g('ego_ade'):.2f}/{g('ego_fde'):.2f} (CV {g('cv_ego_ade'):.2f}/"
                  f"{g('cv_ego_fde'):.2f}) | SV@3s minADE/minFDE {g('sv_minade'):.2f}/{g('sv_minfde'):.2f} miss@2m "
                  f"{g('sv_miss2'):.3f} (CV {g('cv_sv_ade'):.2f}/{g('cv_sv_fde'):.2f}) | ego-nbr SV minADE "
                  f"{g('nb_sv_minade'):.2f} | SV minADE CMP {g('cmp_sv_minade'):.3f} vs MPP {g('mppc_sv_minade'):.3f}"
                  f"{' *' if is_best else ''}", flush=True)
        dd.barrier()
        if a.patience is not None and stale >= a.patience:
            say(f"early stop: no better score for {stale} epochs", flush=True)
            break
    say(f"done in {time.time() - t_train:.0f} s; best score {best:.3f}", flush=True)
    dd.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
