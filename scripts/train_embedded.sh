#!/usr/bin/env bash
# The embedded policy's whole recipe, timed by phase: two scripted-demo recordings in parallel (one per
# core), then prefix caching and expert training on one core. Writes the checkpoint to OUT (default: a
# fresh dir in the cache; pass assets/embedded to replace the shipped one) and the phase times to
# WORK/phases.txt.   Usage: scripts/train_embedded.sh [OUT] [WORK]
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-$HOME/.cache/vlalens/retrained}
W=${2:-$HOME/.cache/vlalens/train-embedded3}
V=.venv/bin/vlalens
export OMP_NUM_THREADS=1
mkdir -p "$W"
t0=$(date +%s)
$V record-demos --episodes 40 --seed 10 --inits 0:40 --noise 0.2 --out "$W/dataset0" > "$W/record0.log" 2>&1 &
$V record-demos --episodes 40 --seed 11 --inits 0:40 --noise 0.2 --out "$W/dataset1" > "$W/record1.log" 2>&1
wait
t1=$(date +%s)
$V train-embedded --dataset "$W/dataset0" "$W/dataset1" --steps 3000 --batch 32 --frame-stride 3 --work "$W" \
    --out "$OUT" > "$W/train.log" 2>&1
t2=$(date +%s)
.venv/bin/python - "$OUT/meta.json" "$t0" "$t1" "$t2" <<'PY' | tee "$W/phases.txt"
import json, sys
meta, t0, t1, t2 = json.load(open(sys.argv[1])), *map(int, sys.argv[2:])
m = meta["minutes"]
print(f"record {(t1 - t0) / 60:.1f} min (two processes), cache {m['cache']:.1f} min, train {m['train']:.1f} min, "
      f"total {(t2 - t0) / 60:.1f} min; loss {meta['loss_first50']:.2f} -> {meta['loss_last50']:.2f}")
PY
