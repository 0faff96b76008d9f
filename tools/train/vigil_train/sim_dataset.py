"""Export a training / validation set with the simulator's `vigil dataset`, per scenario type,
skipping scenarios the simulator cannot generate (a panic in one scenario would otherwise end
the whole export): a failing range is split in halves down to single scenarios, which are
skipped and listed in `OUT/export.json`.

    python -m vigil_train.sim_dataset --vigil target/release/vigil --split train \\
        --per-type 160 --features v2 --out $DATA/train
    python -m vigil_train.sim_dataset --vigil target/release/vigil --split val \\
        --per-type 10 --stride 5 --features v2 --out $DATA/val

Each (type, range) goes to `OUT/<type>_<first>_<count>/`; pass `OUT/*` to train.py (or OUT:
the loader accepts a directory of such directories through `expand_dirs`). Suite files are
written to `OUT/suites/` (train: 30 s drives like config/suites/train.toml; val: the
config/suites/val.toml scenarios, 15 s).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import time

TYPES = [
    "following_lane_with_lead", "stopping_with_lead", "stationary_in_traffic", "high_magnitude_speed",
    "low_magnitude_speed", "changing_lane", "near_multiple_vehicles", "behind_long_vehicle",
    "starting_left_turn", "starting_right_turn", "traversing_traffic_light_intersection",
    "high_lateral_acceleration", "waiting_for_pedestrian_to_cross", "traversing_pickup_dropoff",
]


def run_range(a, kind: str, first: int, count: int, report: dict) -> int:
    name = f"{kind}_{first}_{count}"
    suite = os.path.join(a.out, "suites", f"{a.split}_{name}.toml")
    with open(suite, "w") as f:
        f.write(f'name = "{a.split}_{name}"\nsplit = "{a.split}"\nduration = {a.duration}\n'
                f'per_type = {count}\ntypes = ["{kind}"]\nfirst_index = {first}\n')
    out = os.path.join(a.out, name)
    shutil.rmtree(out, ignore_errors=True)
    cmd = [a.vigil, "dataset", "--split", a.split, "--suite", suite, "--scenarios", str(count),
           "--stride", str(a.stride), "--jobs", str(a.jobs), "--shard-size", str(a.shard_size), "--features", a.features,
           "--perturb", str(a.perturb), "--out", out]
    if a.dagger:
        cmd += ["--dagger", "--no-expert"] + sum((["--set", kv] for kv in a.set), [])
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=a.repo)
    if r.returncode == 0:
        line = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else ""
        report["ranges"].append({"type": kind, "first": first, "count": count, "dir": name, "log": line})
        n = int(line.split()[1]) if line.startswith("wrote") else 0
        return n
    shutil.rmtree(out, ignore_errors=True)
    err = [x for x in r.stderr.splitlines() if "panicked" in x or "Error" in x or "error" in x]
    if count == 1:
        report["skipped"].append({"type": kind, "index": first, "error": " | ".join(err[:2])})
        print(f"  skipped {kind} #{first}: {' | '.join(err[:1])}", flush=True)
        return 0
    half = count // 2
    return run_range(a, kind, first, half, report) + run_range(a, kind, first + half, count - half, report)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vigil", required=True, help="the vigil binary")
    ap.add_argument("--repo", default=os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", "..")))
    ap.add_argument("--split", choices=["train", "val"], required=True)
    ap.add_argument("--per-type", type=int, required=True)
    ap.add_argument("--first-index", type=int, default=0)
    ap.add_argument("--duration", type=float, help="seconds per scenario (train 30, val 15)")
    ap.add_argument("--stride", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--shard-size", type=int, default=1000)
    ap.add_argument("--types", nargs="*", default=TYPES)
    ap.add_argument("--features", choices=["v1", "v2"], default="v2",
                    help="feature rules of the samples (vigil dataset --features; v1 for a v1 model)")
    ap.add_argument("--perturb", type=int, default=0,
                    help="perturbed copies per window: the expert's recovery from a drifted ego (vigil dataset --perturb)")
    ap.add_argument("--dagger", action="store_true",
                    help="one round of DAgger: run the stack (--set model.path=...) and label the visited states "
                         "with the expert (vigil dataset --dagger --no-expert)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="config override for the stack under --dagger, e.g. model.path=/path/to/round1")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    a.vigil = os.path.abspath(a.vigil)
    if a.duration is None:
        a.duration = 30.0 if a.split == "train" else 15.0
    os.makedirs(os.path.join(a.out, "suites"), exist_ok=True)
    report = {"split": a.split, "per_type": a.per_type, "first_index": a.first_index, "stride": a.stride, "features": a.features,
              "duration": a.duration, "vigil": a.vigil, "ranges": [], "skipped": []}
    t0 = time.time()
    total = 0
    for kind in a.types:
        n = run_range(a, kind, a.first_index, a.per_type, report)
        total += n
        print(f"{kind}: {n} samples (total {total}, {time.time() - t0:.0f} s)", flush=True)
    report["samples"] = total
    report["seconds"] = time.time() - t0
    with open(os.path.join(a.out, "export.json"), "w") as f:
        json.dump(report, f, indent=1)
    print(f"wrote {total} samples to {a.out} in {time.time() - t0:.0f} s; skipped {len(report['skipped'])} scenarios")


if __name__ == "__main__":
    main()
