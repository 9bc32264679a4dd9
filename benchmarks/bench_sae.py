"""SAE steering overhead: a d_sae=8192 TopK SAE edit at vlm.L16.resid_post vs the unsteered policy.

Claim: the edit adds <= 10 % to the time of computing an action chunk on the embedded SmolVLA-135.
Both conditions run interleaved in one process (same load, same warm caches); we report the ratio of
medians, plus the edit alone timed on the same prefix activation (robust to a noisy, shared machine).

    .venv/bin/python benchmarks/bench_sae.py [--reps 7] [--d-sae 8192]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--d-sae", type=int, default=8192)
    ap.add_argument("--layer", type=int, default=16)
    args = ap.parse_args()

    from sae_lens.saes.topk_sae import TopKSAE, TopKSAEConfig

    from core.models import load_model
    from core.sae.intervene import SaeEdit

    model = load_model()
    torch.manual_seed(0)
    sae = TopKSAE(TopKSAEConfig(d_in=model.info.d_model, d_sae=args.d_sae, k=32)).eval()
    v = torch.zeros(args.d_sae)
    v[torch.randperm(args.d_sae)[:40]] = torch.randn(40)
    edit = SaeEdit(sae, 4.0, vector=v)
    hook = f"vlm.L{args.layer}.resid_post"
    obs = model.example_observation("open the gripper and put the bowl on the plate")
    noise = torch.randn(1, model.info.chunk_size, model.policy.config.max_action_dim, generator=torch.Generator().manual_seed(0))

    def chunk(steered: bool) -> float:
        t = time.perf_counter()
        if steered:
            with model.hooks([(hook, edit)]):
                model.predict_chunk(obs, noise=noise)
        else:
            model.predict_chunk(obs, noise=noise)
        return time.perf_counter() - t

    chunk(False), chunk(True)  # warm-up
    base, steer = [], []
    for _ in range(args.reps):
        base.append(chunk(False))
        steer.append(chunk(True))
    with model.run_with_cache([hook]) as cache:
        model.run_prefix(obs)
    act = cache[hook][0]
    edit(act)
    t = time.perf_counter()
    for _ in range(20):
        edit(act)
    t_edit = (time.perf_counter() - t) / 20
    mb, ms = statistics.median(base), statistics.median(steer)
    print(f"SAE edit overhead (d_sae {args.d_sae}, {hook}, prefix {act.shape[1]} tokens, {args.reps} reps):")
    print(f"  unsteered chunk  median {mb * 1e3:8.1f} ms")
    print(f"  steered chunk    median {ms * 1e3:8.1f} ms   ratio {ms / mb:.3f}  (target <= 1.10)")
    print(f"  edit alone              {t_edit * 1e3:8.2f} ms   = {t_edit / mb:.1%} of an unsteered chunk")
    return 0


if __name__ == "__main__":
    sys.exit(main())
