#!/usr/bin/env bash
# Reproduce the shipped checkpoint config/model/ and the parity fixtures from scratch:
# simulator build, dataset export (train + val), training, export, fixtures, evaluation.
#
#   tools/train/reproduce.sh                 # DATA=../vigil-data (beside the repo) PY=~/venv/bin/python EPOCHS=8
#   DATA=/tmp/vd EPOCHS=1 tools/train/reproduce.sh
#
# Stopped? Run it again with the same settings: the exports that finished are kept
# ($DATA/*/export.json) and training continues from $DATA/run/last.pt (--resume); the
# committed tools/train/run/last.pt seeds an empty $DATA/run, so a run continues on a fresh
# machine (the dataset is regenerated deterministically). A run stopped by hand: snapshot it
# with `python -m vigil_train.snapshot --run $DATA/run --out tools/train/run` and commit.
#
# Everything large goes to $DATA (outside the repo); only config/model/* and
# services/model/tests/fixtures/parity.safetensors are written inside it.
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
DATA="${DATA:-$REPO/../vigil-data}"
PY="${PY:-$HOME/venv/bin/python}"
EPOCHS="${EPOCHS:-8}"
BATCH="${BATCH:-256}"
# Epochs 1-3 of the committed run were trained at LR 2e-3 / clip 5; epoch 4 at those diverged
# (val ego ADE 2.04 -> 14.95 m), so the run continues from epoch 3 at 1e-3 / clip 2.
LR="${LR:-1e-3}"
CLIP="${CLIP:-2.0}"
VERSION="${VERSION:-v2}"           # v2 (MODEL.md "v2": SVs decoded for the monitor's 3 s), v3 or v1
DECODE_NEIGHBOURS="${DECODE_NEIGHBOURS:-4}"   # the ego's first 4 ranked neighbours decoded, the others at constant velocity
FEATURES="${FEATURES:-v2}"         # feature rules of the export (MODEL.md "Feature rules"; v1 for a v1 model)
SEED="${SEED:-1}"
PER_TYPE="${PER_TYPE:-180}"        # 14 types x 180 scenarios x 23 windows x (1 + PERTURB) ~ 174 000 samples
PERTURB="${PERTURB:-2}"            # perturbed forks per window, labelled by the expert's recovery
WEAK="${WEAK:-starting_right_turn starting_left_turn high_lateral_acceleration changing_lane waiting_for_pedestrian_to_cross traversing_pickup_dropoff}"
WEAK_EXTRA="${WEAK_EXTRA:-60}"     # more scenarios of the weak types (closed-loop scores < 75 at 9fede2a): ~24 800 samples
DAGGER_PER_TYPE="${DAGGER_PER_TYPE:-40}"   # one DAgger round: ~12 900 states visited by DAGGER_FROM's model
DAGGER_FROM="${DAGGER_FROM:-97bbd35}"      # the commit whose config/model drives the DAgger round (the v1 checkpoint)
export OMP_WAIT_POLICY=PASSIVE
cd "$REPO"
t0=$(date +%s)

echo "== build the simulator"
cargo build --release -p vigil
mkdir -p "$DATA/bin"
cp target/release/vigil "$DATA/bin/vigil"      # a snapshot: others may rebuild target/

cd tools/train
export_once() {   # export_once DIR ARGS...: skip an export that finished before
    local dir="$1"; shift
    if [ -f "$dir/export.json" ]; then echo "   $dir: done before"; return; fi
    "$PY" -m vigil_train.sim_dataset --vigil "$DATA/bin/vigil" --features "$FEATURES" --out "$dir" "$@"
}
echo "== dataset (train seeds: expert + perturbed forks, weak types oversampled, one DAgger round; val = config/suites/val.toml)"
export_once "$DATA/train" --split train --per-type "$PER_TYPE" --perturb "$PERTURB"
# shellcheck disable=SC2086
export_once "$DATA/train_weak" --split train --first-index "$PER_TYPE" --per-type "$WEAK_EXTRA" \
    --perturb "$PERTURB" --types $WEAK
mkdir -p "$DATA/round0"
for f in model.json model.safetensors; do
    git -C "$REPO" show "$DAGGER_FROM:config/model/$f" > "$DATA/round0/$f"
done
export_once "$DATA/dagger1" --split train --per-type "$DAGGER_PER_TYPE" --dagger --set "model.path=$DATA/round0"
export_once "$DATA/val" --split val --per-type 10 --stride 5

echo "== train"
mkdir -p "$DATA/run"
if [ ! -f "$DATA/run/last.pt" ] && [ -f "$REPO/tools/train/run/last.pt" ]; then
    for f in last.pt best.pt metrics.json; do       # best.pt: weights only
        cp "$REPO/tools/train/run/$f" "$DATA/run/$f"
    done
fi
"$PY" -m torch.distributed.run --standalone --nproc_per_node 2 -m vigil_train.train \
    --data "$DATA/train" "$DATA/train_weak" "$DATA/dagger1" --val "$DATA/val" --version "$VERSION" \
    --decode-neighbours "$DECODE_NEIGHBOURS" --epochs "$EPOCHS" --batch "$BATCH" --lr "$LR" --clip "$CLIP" \
    --out "$DATA/run" --seed "$SEED" --resume --no-progress

"$PY" -m vigil_train.snapshot --run "$DATA/run" --out "$REPO/tools/train/run"   # resumable from the repo

echo "== export, fixtures, evaluation"
"$PY" -m vigil_train.export --ckpt "$DATA/run/best.pt" --out "$REPO/config/model"
"$PY" -m vigil_train.fixtures --model "$REPO/config/model" --data "$DATA/val" \
    --out "$REPO/services/model/tests/fixtures/parity.safetensors"
"$PY" -m vigil_train.evaluate --model "$REPO/config/model" --data "$DATA/val" --json "$DATA/run/eval_val.json"

echo "== done in $(( $(date +%s) - t0 )) s"
