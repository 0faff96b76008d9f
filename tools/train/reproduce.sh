#!/usr/bin/env bash
# Reproduce the shipped checkpoint config/model/ and the parity fixtures from scratch:
# simulator build, dataset export (train + val), training, export, fixtures, evaluation.
#
#   tools/train/reproduce.sh                 # DATA=../vigil-data (beside the repo) PY=~/venv/bin/python EPOCHS=6
#   DATA=/tmp/vd EPOCHS=1 tools/train/reproduce.sh
#
# Everything large goes to $DATA (outside the repo); only config/model/* and
# services/model/tests/fixtures/parity.safetensors are written inside it.
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
DATA="${DATA:-$REPO/../vigil-data}"
PY="${PY:-$HOME/venv/bin/python}"
EPOCHS="${EPOCHS:-6}"
BATCH="${BATCH:-128}"
VERSION="${VERSION:-v3}"           # v3 (MODEL.md "v3"), v2 or v1
FEATURES="${FEATURES:-v2}"         # feature rules of the export (MODEL.md "Feature rules"; v1 for a v1 model)
SEED="${SEED:-1}"
PER_TYPE="${PER_TYPE:-160}"        # 14 types x 160 scenarios x 23 windows ~ 51 500 samples
export OMP_WAIT_POLICY=PASSIVE
cd "$REPO"
t0=$(date +%s)

echo "== build the simulator"
cargo build --release -p vigil
mkdir -p "$DATA/bin"
cp target/release/vigil "$DATA/bin/vigil"      # a snapshot: others may rebuild target/

cd tools/train
echo "== dataset (train seeds; val = the config/suites/val.toml scenarios)"
"$PY" -m vigil_train.sim_dataset --vigil "$DATA/bin/vigil" --split train --per-type "$PER_TYPE" \
    --features "$FEATURES" --out "$DATA/train"
"$PY" -m vigil_train.sim_dataset --vigil "$DATA/bin/vigil" --split val --per-type 10 --stride 5 \
    --features "$FEATURES" --out "$DATA/val"

echo "== train"
"$PY" -m torch.distributed.run --standalone --nproc_per_node 2 -m vigil_train.train \
    --data "$DATA/train" --val "$DATA/val" --version "$VERSION" --epochs "$EPOCHS" --batch "$BATCH" \
    --out "$DATA/run" --seed "$SEED" --resume --no-progress

echo "== export, fixtures, evaluation"
"$PY" -m vigil_train.export --ckpt "$DATA/run/best.pt" --out "$REPO/config/model"
"$PY" -m vigil_train.fixtures --model "$REPO/config/model" --data "$DATA/val" \
    --out "$REPO/services/model/tests/fixtures/parity.safetensors"
"$PY" -m vigil_train.evaluate --model "$REPO/config/model" --data "$DATA/val" --json "$DATA/run/eval_val.json"

echo "== done in $(( $(date +%s) - t0 )) s"
