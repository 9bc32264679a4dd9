#!/usr/bin/env bash
# The embedded policy's whole recipe, timed by phase: two scripted-demo recordings in parallel (one per core;
# every graspable of libero_object task 0's scene named in turn, 8 init states each), then on one core the
# vision tower (object and gripper positions from the frames), prefix caching and expert training. Phases are
# resumable: a recording whose dataset is complete is kept, the vision tower is reloaded from WORK when its
# recipe is unchanged. Writes the checkpoint to OUT (default: a fresh dir in the cache; pass assets/embedded
# to replace the shipped one) and the phase times to WORK/phases.txt.
# Usage: scripts/train_embedded.sh [OUT] [WORK] [EXPERT_STEPS]
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-$HOME/.cache/vlalens/retrained}
W=${2:-$HOME/.cache/vlalens/train-seeing}
STEPS=${3:-2500}
V=.venv/bin/vlalens
export OMP_NUM_THREADS=1
mkdir -p "$W"
t0=$(date +%s)
record() {  # dataset seed inits: skipped when an earlier run finished it
  [ -f "$W/$1/vlalens_record.json" ] && return 0
  $V record-demos --episodes 48 --seed "$2" --inits "$3" --noise 0.2 --objects all --out "$W/$1" > "$W/$1.log" 2>&1
}
record dataset0 10 0:8 &
record dataset1 11 8:16
wait
t1=$(date +%s)
$V train-embedded --dataset "$W/dataset0" "$W/dataset1" --vision-steps 1500 --steps "$STEPS" --batch 32 \
    --frame-stride 3 --work "$W" --out "$OUT" > "$W/train.log" 2>&1
t2=$(date +%s)
.venv/bin/python - "$OUT/meta.json" "$t0" "$t1" "$t2" <<'PY' | tee "$W/phases.txt"
import json, sys
meta, t0, t1, t2 = json.load(open(sys.argv[1])), *map(int, sys.argv[2:])
m = meta["minutes"]
v = meta["vision"] if isinstance(meta["vision"], dict) else {}
print(f"record {(t1 - t0) / 60:.1f} min (two processes), vision {m['vision']:.1f} min, cache {m['cache']:.1f} min, "
      f"train {m['train']:.1f} min, total {(t2 - t0) / 60:.1f} min; expert loss {meta['loss_first50']:.2f} -> "
      f"{meta['loss_last50']:.2f}; held-out cell accuracy {v.get('after', {}).get('cell_accuracy', float('nan')):.2f}")
PY
