"""Is bf16 faster than fp32 on this CPU at the embedded action expert's training shapes? Each GEMM of
one training step (batch 32 x chunk 16 = 512 expert tokens, width 96, 9 heads x 64, FFN 256, cross-
attention K/V over 35 cached prefix tokens: the embedded policy's prefixes are 33–35 long), forward and
backward, timed in fp32 and bf16 in one run (interleaved, best of `--repeats`), plus one large square GEMM as the roofline. With `--step`, one
real training step of the expert (LeRobot's denoise_step + the flow-matching loss, backward, AdamW)
with LeRobot's eager attention, with the fused attention the training uses, and that under
`torch.autocast("cpu", torch.bfloat16)`.

    .venv/bin/python benchmarks/bench_bf16.py [--threads 1] [--repeats 5] [--step]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

B, CHUNK, PREFIX = 32, 16, 35
TOK = B * CHUNK
# (name, M, K, N, count per training step): y[M, N] = x[M, K] @ w[K, N]; 30 expert layers, 15 of them
# cross-attention (K/V projected from the VLM's cached 192-wide K/V), 15 self-attention.
SHAPES = [
    ("q_proj fwd", TOK, 96, 576, 30), ("o_proj fwd", TOK, 576, 96, 30),
    ("gate/up fwd", TOK, 96, 256, 60), ("down fwd", TOK, 256, 96, 30),
    ("self k/v fwd", TOK, 96, 192, 30), ("cross k/v fwd", B * PREFIX, 192, 192, 30),
    ("q_proj dX", TOK, 576, 96, 30), ("q_proj dW", 576, TOK, 96, 30),
    ("gate/up dW", 256, TOK, 96, 60), ("cross k/v dW", 192, B * PREFIX, 192, 30),
    ("roofline 2048^3", 2048, 2048, 2048, 1),
]


def best_of(fn, repeats: int, inner: int) -> float:
    fn()
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(inner):
            fn()
        best = min(best, (time.perf_counter() - t) / inner)
    return best


def bench_gemms(repeats: int) -> None:
    print(f"{'GEMM':<16}{'M x K x N':>20}{'fp32 us':>10}{'bf16 us':>10}{'fp32 GF/s':>11}{'bf16 GF/s':>11}{'bf16 x':>8}")
    tot32 = tot16 = 0.0
    for name, m, k, n, count in SHAPES:
        x, w = torch.randn(m, k), torch.randn(k, n)
        xb, wb = x.bfloat16(), w.bfloat16()
        inner = max(1, int(2e8 // (2 * m * k * n)))
        t32 = best_of(lambda: x @ w, repeats, inner)
        t16 = best_of(lambda: xb @ wb, repeats, inner)
        flop = 2 * m * k * n
        if count > 1:
            tot32, tot16 = tot32 + count * t32, tot16 + count * t16
        print(f"{name:<16}{f'{m} x {k} x {n}':>20}{1e6 * t32:>10.0f}{1e6 * t16:>10.0f}{flop / t32 / 1e9:>11.1f}"
              f"{flop / t16 / 1e9:>11.1f}{t32 / t16:>8.2f}")
    print(f"these GEMMs, summed per training step: fp32 {1e3 * tot32:.0f} ms, bf16 {1e3 * tot16:.0f} ms "
          f"({tot32 / tot16:.2f}x)")


def synthetic_cache(policy, n: int, g: torch.Generator) -> tuple[dict, torch.Tensor, torch.Tensor]:
    """`n` random cached prefixes of the embedded model's shapes (PREFIX tokens, fp16, as pad_cache keeps
    them), with random action-chunk targets and an all-real pad mask: what a training step reads."""
    from core.training.cache import pad_cache

    wx = policy.model.vlm_with_expert
    L, heads, dim = len(wx.lm_expert.layers), wx.config.text_config.num_key_value_heads, 64
    cache = pad_cache({"keys": [torch.randn(L, PREFIX, heads, dim, generator=g).half() for _ in range(n)],
                       "values": [torch.randn(L, PREFIX, heads, dim, generator=g).half() for _ in range(n)],
                       "masks": [torch.ones(PREFIX, dtype=torch.bool) for _ in range(n)]})
    targets = torch.randn(n, policy.config.chunk_size, policy.config.max_action_dim, generator=g)
    return cache, targets, torch.ones(n, policy.config.chunk_size, dtype=torch.bool)


def bench_step(repeats: int) -> None:
    """One real training step of the expert on random cached prefixes of the embedded model's shapes:
    LeRobot's eager attention vs the fused `sdpa_attention` (fp32), and fused under bf16 autocast."""
    from core.models.embedded.build import build_policy
    from core.training import train_only
    from core.training.embedded import flow_matching_loss, fused_attention, trainable_parameters

    policy = build_policy(state_dim=14, train_state_proj=False)
    inner = policy.model
    L = len(inner.vlm_with_expert.lm_expert.layers)
    n = 64
    g = torch.Generator().manual_seed(0)
    cache, targets, pad = synthetic_cache(policy, n, g)
    params = trainable_parameters(policy)
    train_only(inner, params)
    opt = torch.optim.AdamW(params, lr=1e-4)

    def step(fused: bool, bf16: bool):
        rows = torch.randint(0, n, (B,), generator=g).tolist()
        noise = torch.randn((B, *targets.shape[1:]), generator=g)
        t = torch.rand(B, generator=g) * 0.998 + 0.001
        with fused_attention(policy) if fused else contextlib.nullcontext():
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                loss = flow_matching_loss(policy, cache, targets, pad, rows, noise, t)
            opt.zero_grad()
            loss.backward()
        opt.step()

    variants = {"eager fp32 (LeRobot's attention)": (False, False), "fused fp32": (True, False),
                "fused bf16 autocast": (True, True)}
    res = {}
    for _ in range(repeats):  # interleaved
        for name, (fused, bf16) in variants.items():
            t0 = time.perf_counter()
            step(fused, bf16)
            res.setdefault(name, []).append(time.perf_counter() - t0)
    base = min(res[next(iter(variants))])
    for name in variants:
        best = min(res[name])
        print(f"[step] one expert training step (batch {B}, chunk {policy.config.chunk_size}, {L} layers), {name}: "
              f"{1e3 * best:.0f} ms ({base / best:.2f}x)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--step", action="store_true", help="also time one real expert training step")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cpu = torch.backends.cpu.get_cpu_capability()
    print(f"[machine] {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}, torch {torch.__version__}, "
          f"CPU capability {cpu}, mkldnn bf16 {torch.ops.mkldnn._is_mkldnn_bf16_supported()}, "
          f"{args.threads} thread(s)")
    bench_gemms(args.repeats)
    if args.step:
        bench_step(args.repeats)


if __name__ == "__main__":
    main()
