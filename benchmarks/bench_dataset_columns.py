"""Claim: reading one field of every frame with core.dataset_columns.column costs a small fraction of iterating
the dataset's own column, which decodes every frame's camera images too. Times both on the first N frames of
a recorded dataset (vlalens record-demos), in one run, and prints the ratio and what a whole pass over the
dataset costs each way.
  .venv/bin/python benchmarks/bench_dataset_columns.py --dataset DIR [--frames 500] [--key action]
"""

import argparse
import time
from pathlib import Path

import numpy as np


def main() -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from core.dataset_columns import column

    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", type=Path, required=True)
    ap.add_argument("--frames", type=int, default=500)
    ap.add_argument("--key", default="action")
    a = ap.parse_args()
    ds = LeRobotDataset("vlalens/bench", root=a.dataset)
    n = min(a.frames, len(ds))
    part = ds.hf_dataset.select(range(n))
    t = time.perf_counter()
    rows = np.stack([np.asarray(v) for v in part[a.key]])  # the dataset's own column: each row decoded whole
    t_rows = time.perf_counter() - t
    t = time.perf_counter()
    whole = column(ds, a.key)  # every frame of the dataset, not only the first n
    t_column = time.perf_counter() - t
    assert np.array_equal(rows, whole[:n]), "the two reads disagree"
    per_rows, per_column = t_rows / n, t_column / len(ds)
    print(f"{a.key!r}, {len(ds)} frames: the dataset's column {per_rows * 1e3:.3f} ms/frame (first {n}), column() "
          f"{per_column * 1e3:.4f} ms/frame (all); ratio {per_rows / per_column:.0f}x; a whole pass "
          f"{per_rows * len(ds):.1f} s vs {t_column:.2f} s")


if __name__ == "__main__":
    main()
