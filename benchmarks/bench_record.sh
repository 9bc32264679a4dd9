#!/usr/bin/env bash
# Claim: recording scripted demonstrations (the recipe's longest phase) is faster than at an earlier commit,
# and records the same dataset. Times `vlalens record-demos` of the same episodes at BEFORE (a git worktree)
# and at the working tree, interleaved ROUNDS times so machine load hits both alike, then compares every
# frame of the two datasets (images, state, action, labels).
#   benchmarks/bench_record.sh [BEFORE_COMMIT] [EPISODES] [ROUNDS]
set -euo pipefail
cd "$(dirname "$0")/.."
BEFORE=${1:-5f9368e}
EPISODES=${2:-6}
ROUNDS=${3:-2}
PY=$PWD/.venv/bin/python
W=$(mktemp -d)
trap 'git worktree remove --force "$W/before" >/dev/null 2>&1 || true; rm -rf "$W"' EXIT
git worktree add -q --detach "$W/before" "$BEFORE"
export OMP_NUM_THREADS=1
for r in $(seq "$ROUNDS"); do
  for tree in "$W/before" "$PWD"; do
    name=$([ "$tree" = "$PWD" ] && echo now || echo "$BEFORE")
    t=$(date +%s.%N)
    (cd "$tree" && "$PY" -m core record-demos --episodes "$EPISODES" --seed 10 --inits 0:8 --noise 0.2 \
        --objects all --out "$W/$name" > "$W/$name.log" 2>&1)
    "$PY" -c "import json, time; a = json.load(open('$W/$name/vlalens_record.json'))['attempts']
print(f'round $r, $name: {time.time() - $t:.1f} s for {a} attempts')"
  done
done
"$PY" - "$W/$BEFORE" "$W/now" <<'PY' 2>/dev/null
import sys, torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
a, b = (LeRobotDataset("vlalens/libero_object_0", root=r) for r in sys.argv[1:])
keys = ("observation.images.image", "observation.state", "action", "label.points")
bad = sum(len(a) != len(b) or any(not torch.equal(a[i][k], b[i][k]) for k in keys) for i in range(min(len(a), len(b))))
print(f"{len(a)} and {len(b)} frames; frames that differ: {bad}")
PY
