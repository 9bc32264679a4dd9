"""Claim: pad_cache's malloc_trim keeps a caching process's memory near what it holds. Caches the first N
training frames of a recorded dataset (vlalens record-demos; a random vision tower) in two fresh processes,
with and without the trim, and prints each one's anonymous memory before caching, after, and after pad_cache.
  .venv/bin/python benchmarks/bench_cache_memory.py --dataset DIR [--frames 800] [--frame-stride 6]
"""

import argparse
import subprocess
import sys
from pathlib import Path

from watch_memory import kb  # beside this file: run as a script, its folder is on sys.path


def anon_gb() -> float:
    return kb(Path("/proc/self/smaps_rollup"), "Anonymous:") / 2**20


def one(dataset: Path, frames: int, stride: int, trim: bool) -> None:
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.factory import make_pre_post_processors

    from core.models.embedded.build import build_policy
    from core.training import cache as C
    from core.training import embedded as T

    if not trim:
        C.release_freed_memory = lambda: None
    torch.set_num_threads(1)
    ds = LeRobotDataset("vlalens/bench", root=dataset)
    cameras = tuple(k.removeprefix("observation.images.") for k in ds.features if k.startswith("observation.images."))
    policy = build_policy(state_dim=ds.features["observation.state"]["shape"][0], cameras=cameras)
    pre, _ = make_pre_post_processors(policy.config, dataset_stats=T.dataset_stats([ds]))
    before = anon_gb()
    lists = C.cache_prefixes(policy, pre, ds, C.training_frames(ds, stride)[:frames])
    cached = anon_gb()
    part = C.pad_cache(lists)
    padded = anon_gb()
    size = sum(t.numel() * t.element_size() for t in part.values()) / 2**30
    print(f"trim {'on ' if trim else 'off'}: {before:.2f} GB before caching, {cached:.2f} after, {padded:.2f} after "
          f"pad_cache (the padded cache itself: {size:.2f} GB)", flush=True)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", type=Path, required=True)
    ap.add_argument("--frames", type=int, default=800)
    ap.add_argument("--frame-stride", type=int, default=6)
    ap.add_argument("--mode", choices=["on", "off"], default=None, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.mode:
        one(a.dataset, a.frames, a.frame_stride, a.mode == "on")
    else:
        for mode in ("off", "on"):  # each in a fresh process: what one run freed must not help the other
            subprocess.run([sys.executable, __file__, "--dataset", str(a.dataset), "--frames", str(a.frames),
                            "--frame-stride", str(a.frame_stride), "--mode", mode], check=True)
