"""Embedded SmolVLA-135 latency and hook overhead, measured side by side in one run.

    .venv/bin/python benchmarks/bench_models.py [--repeats N] [--threads T]
"""

from __future__ import annotations

import argparse
import time

import torch

from core.models import load_model


def time_chunks(model, obs, repeats):
    times = []
    for i in range(repeats):
        model.reset()
        torch.manual_seed(i)
        t = time.perf_counter()
        model.select_action(obs)
        times.append(time.perf_counter() - t)
    return sorted(times)[len(times) // 2]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1: fastest on this shared 2-core box)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = load_model(None, "cpu")
    obs = model.example_observation("pick up the alphabet soup and place it in the basket")
    time_chunks(model, obs, 2)  # warm-up
    noop = [(n, lambda a, c: None) for n in model.hook_names() if ".mlp.act" in n]
    # Interleave plain and hooked runs so load changes hit both alike.
    plain, hooked = [], []
    for _ in range(3):
        plain.append(time_chunks(model, obs, args.repeats))
        with model.hooks(noop):
            hooked.append(time_chunks(model, obs, args.repeats))
    chunk, chunk_h = min(plain), min(hooked)
    model.reset()
    model.select_action(obs)
    t = time.perf_counter()
    for _ in range(model.info.n_action_steps - 1):
        model.select_action(obs)
    queued = (time.perf_counter() - t) / (model.info.n_action_steps - 1)
    print(f"new chunk ({model.info.chunk_size} actions, {model.policy.config.num_steps} denoising steps): {chunk:.3f} s")
    print(f"queued action: {queued * 1000:.1f} ms")
    print(f"no-op hooks on all {len(noop)} mlp.act points: {chunk_h:.3f} s per chunk; overhead ratio {chunk_h / chunk:.3f}")


if __name__ == "__main__":
    main()
