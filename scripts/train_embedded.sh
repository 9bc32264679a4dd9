#!/usr/bin/env bash
# The embedded policy's whole recipe from scratch, timed by phase, both cores busy wherever the work splits:
#   record  four scripted-demo recordings, two at a time (every graspable of libero_object task 0's scene
#           named in turn; init states 0-7, 8-15, 16-27, 28-39; 240 episodes)
#   vision  the vision tower on all four datasets' frames (object and gripper positions), one process
#   cache   the VLM prefixes of the training frames, two processes (one pair of datasets each)
#   expert  the action expert on all four, one process (it needs the whole cache in the page cache)
# Every phase is resumable: a finished recording, the vision tower of the same recipe and datasets, and every
# cached dataset are kept in WORK and reused. Writes the checkpoint to OUT (default: a fresh dir in the
# cache; pass assets/embedded to replace the shipped one) and the phase times to WORK/phases.txt.
# Usage: [CAMERAS=image] [FRAME_STRIDE=3] scripts/train_embedded.sh [OUT] [WORK] [EXPERT_STEPS]
#   CAMERAS  the cameras recorded and read by the policy (default: the agent view and the wrist, "image
#            image2"; "image" for the agent view alone, in a WORK of its own). The wrist build placed 21 of
#            30 named objects against 16 of 30 for the agent view alone (docs/results/objects.md). A wrist
#            frame's cache is 45/29 the agent view's, so its FRAME_STRIDE defaults to 6 (3 for the agent view
#            alone): ~16 GB for four datasets, and training needs the whole cache in the page cache
set -euo pipefail
cd "$(dirname "$0")/.."
CAMERAS=${CAMERAS:-image image2}
FRAME_STRIDE=${FRAME_STRIDE:-$([ "$CAMERAS" = image ] && echo 3 || echo 6)}
OUT=${1:-$HOME/.cache/vlalens/retrained}
W=${2:-$HOME/.cache/vlalens/train-seeing$([ "$CAMERAS" = image ] || echo "-${CAMERAS// /-}")}
STEPS=${3:-3000}
V=.venv/bin/vlalens
export OMP_NUM_THREADS=1
mkdir -p "$W"
record() {  # dataset episodes seed inits: skipped when an earlier run finished it
  [ -f "$W/$1/vlalens_record.json" ] && return 0
  $V record-demos --episodes "$2" --seed "$3" --inits "$4" --noise 0.2 --objects all --cameras $CAMERAS \
    --out "$W/$1" > "$W/$1.log" 2>&1
}
ALL=("$W/dataset0" "$W/dataset1" "$W/dataset2" "$W/dataset3")
train() { $V train-embedded --dataset "${ALL[@]}" --vision-steps 1500 --batch 32 --frame-stride "$FRAME_STRIDE" --work "$W" "$@"; }
t0=$(date +%s)
{ record dataset0 48 10 0:8; record dataset2 72 12 16:28; } &
{ record dataset1 48 11 8:16; record dataset3 72 13 28:40; }
wait
t1=$(date +%s)
train --steps 0 --cache-only > "$W/vision.log" 2>&1
t2=$(date +%s)
train --steps 0 --cache-only "$W/dataset0" "$W/dataset3" > "$W/cache-a.log" 2>&1 &
train --steps 0 --cache-only "$W/dataset1" "$W/dataset2" > "$W/cache-b.log" 2>&1
wait
t3=$(date +%s)
train --steps "$STEPS" --out "$OUT" > "$W/train.log" 2>&1
t4=$(date +%s)
.venv/bin/python - "$OUT/meta.json" "$t0" "$t1" "$t2" "$t3" "$t4" <<'PY' | tee "$W/phases.txt"
import json, sys
meta, (t0, t1, t2, t3, t4) = json.load(open(sys.argv[1])), map(int, sys.argv[2:])
v = meta["vision"] if isinstance(meta["vision"], dict) else {}
print(f"record {(t1 - t0) / 60:.1f} min (two processes), vision {(t2 - t1) / 60:.1f} min, cache {(t3 - t2) / 60:.1f} min "
      f"(two processes), expert {(t4 - t3) / 60:.1f} min, total {(t4 - t0) / 60:.1f} min; expert loss "
      f"{meta['loss_first50']:.2f} -> {meta['loss_last50']:.2f}; held-out cell accuracy "
      f"{v.get('after', {}).get('cell_accuracy', float('nan')):.2f}")
PY
