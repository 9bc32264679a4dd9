"""Claim: the full value-vector projection (all layers, both signs, top-k) costs within 1.5x of a
plain GEMM with the same FLOPs. Prints both, measured in this run, and their ratio.

    .venv/bin/python benchmarks/bench_vocab.py [--k 50] [--repeats 1]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from core.analysis.vocab import project_matrix  # noqa: E402
from core.models.embedded.smollm2 import load_smollm2  # noqa: E402
from core.models.weights import from_causal_lm  # noqa: E402


def reference_gemm(weights, reuse: bool = False) -> float:
    """One torch.matmul per layer of the same shapes: [d_mlp, d_model] @ [d_model, vocab]. reuse: into
    one preallocated output (no page faults of a fresh 300 MB result per layer: the GEMM's own cost)."""
    u = weights.unembed.float()
    buf = torch.empty(weights.down_proj[0].shape[1], u.shape[0]) if reuse else None
    t = time.perf_counter()
    with torch.inference_mode():
        for w in weights.down_proj:
            out = torch.matmul(w.float().T, u.T, out=buf)
            del out
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--k", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=1, help="alternate runs; report the best of each")
    args = ap.parse_args()
    weights = from_causal_lm(*load_smollm2(), name="smollm2-135m")
    d_model, d_mlp = weights.down_proj[0].shape
    flops = 2 * weights.n_layers * d_mlp * d_model * weights.unembed.shape[0]
    print(f"shapes: {weights.n_layers} x [{d_mlp} x {d_model}] @ [{d_model} x {weights.unembed.shape[0]}]"
          f" = {flops / 1e12:.2f} TFLOP, torch threads {torch.get_num_threads()}")
    proj, ref, ref_buf = [], [], []
    for _ in range(args.repeats):  # interleaved, so load from other processes hits all alike
        ref.append(reference_gemm(weights))
        t = time.perf_counter()
        project_matrix(weights, weights.down_proj, k=args.k, final_norm=True, progress=False)
        proj.append(time.perf_counter() - t)
        ref_buf.append(reference_gemm(weights, reuse=True))
    p, r, rb = min(proj), min(ref), min(ref_buf)
    print(f"[machine] load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"projection (top-{args.k}, both signs, final norm): {p:.1f} s")
    print(f"reference GEMM, same FLOPs:                      {r:.1f} s ({flops / r / 1e9:.0f} GFLOP/s)")
    print(f"  the same into one reused output buffer:        {rb:.1f} s ({flops / rb / 1e9:.0f} GFLOP/s)")
    print(f"ratio projection / GEMM: {p / r:.2f} (target <= 1.5); / GEMM into a reused buffer: {p / rb:.2f}")


if __name__ == "__main__":
    main()
