"""What the embedded recipe's two single-process phases gain from the box's second core: one training step
of the vision tower (batch 64 of 128-px frames, the vision phase's) and of the action expert (batch 32 on
cached prefixes, the expert phase's; also batch 64, per sample), each at 1 and at 2 torch threads,
interleaved in one run, best of `--repeats`. (scripts/train_embedded.sh runs every process on one torch
thread: the recording and caching phases as two processes, these two as one.)

    .venv/bin/python benchmarks/bench_training.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402
from bench_bf16 import synthetic_cache  # noqa: E402

from core.training import train_only  # noqa: E402


def expert_step(policy, batch: int):
    """One training step of the expert on random cached prefixes of the embedded model's shapes."""
    from core.training.embedded import flow_matching_loss, fused_attention, trainable_parameters

    n, g = 128, torch.Generator().manual_seed(0)
    cache, targets, pad = synthetic_cache(policy, n, g)
    params = trainable_parameters(policy)
    opt = torch.optim.AdamW(params, lr=1e-4)

    def step():
        train_only(policy.model, params)
        rows = torch.randint(0, n, (batch,), generator=g).tolist()
        noise = torch.randn((batch, *targets.shape[1:]), generator=g)
        t = torch.rand(batch, generator=g) * 0.998 + 0.001
        with fused_attention(policy):
            loss = flow_matching_loss(policy, cache, targets, pad, rows, noise, t)
        opt.zero_grad()
        loss.backward()
        opt.step()

    return step


def vision_step(policy, batch: int = 64):
    """One training step of the vision tower and connector (their forward, a loss on the tokens, backward,
    AdamW); the recipe's heads on the 16 tokens are a few hundred parameters more."""
    from core.training.vision import image_tokens, tower_parameters

    params = tower_parameters(policy)
    opt = torch.optim.AdamW(params, lr=1e-3)
    images = torch.rand(batch, 3, 128, 128, generator=torch.Generator().manual_seed(0))

    def step():
        train_only(policy, params)
        loss = image_tokens(policy, images).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    return step


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    from core.experiments.provenance import cpu_model
    from core.models.embedded.build import build_policy

    policy = build_policy(state_dim=8)
    steps = {"vision tower, batch 64": (vision_step(policy), 64), "expert, batch 32": (expert_step(policy, 32), 32),
             "expert, batch 64": (expert_step(policy, 64), 64)}
    print(f"[machine] {cpu_model()}, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.1f}, torch {torch.__version__}, CPU capability {torch.backends.cpu.get_cpu_capability()}")
    res: dict = {}
    for name, (step, _) in steps.items():
        for threads in (1, 2):  # warm-up: the first step allocates
            torch.set_num_threads(threads)
            step()
    for _ in range(args.repeats):  # interleaved: the VM's speed drifts within a run
        for name, (step, _) in steps.items():
            for threads in (1, 2):
                torch.set_num_threads(threads)
                t0 = time.perf_counter()
                step()
                res.setdefault((name, threads), []).append(time.perf_counter() - t0)
    for name, (_, batch) in steps.items():
        one, two = min(res[(name, 1)]), min(res[(name, 2)])
        print(f"[step] {name}: 1 thread {1e3 * one:.0f} ms ({1e3 * one / batch:.1f} ms/sample), 2 threads "
              f"{1e3 * two:.0f} ms ({1e3 * two / batch:.1f} ms/sample): {one / two:.2f}x")


if __name__ == "__main__":
    main()
