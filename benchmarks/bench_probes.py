"""What the failure meter costs a rollout: a new chunk with and without the FeatureRecorder's read hooks
(the residual means per position group at the meter's layers), interleaved in one run, and the meter's
scoring of one chunk start. Per step = per chunk ÷ the chunk's 8 executed actions. Beside them, what the
chunk-spread baseline costs a sweep: its batched pass of `--draws` noise draws, as a ratio to a chunk.

    .venv/bin/python benchmarks/bench_probes.py [--repeats N] [--layers 0 4 8 ...] [--model DIR]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from core.analysis.failure import ChunkSpread, meter_score
from core.analysis.probes import FeatureRecorder
from core.experiments.provenance import cpu_model
from core.models import load_model
from core.sim.libero import policy_sim


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--layers", type=int, nargs="+", default=[0, 4, 8, 12, 16, 20, 24, 28])
    ap.add_argument("--model", default=None)
    ap.add_argument("--draws", type=int, default=4, help="noise draws of the chunk-spread baseline")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = load_model(args.model)
    sim = policy_sim(model.info, "libero_object", 0, 0, seed=0)
    obs = sim.observation(render=True)
    obs["task"] = [sim.instruction]
    bare, read, spread = [], [], []
    recorder = FeatureRecorder(model, sim, args.layers)
    draws = ChunkSpread(model, args.draws)
    for i in range(args.repeats):
        for timed, hooked in ((bare, False), (read, True)):
            model.reset()
            torch.manual_seed(i)
            t = time.perf_counter()
            if hooked:
                with recorder:
                    model.select_action(obs, step=i)
            else:
                model.select_action(obs, step=i)
            timed.append(time.perf_counter() - t)
        t = time.perf_counter()
        draws(obs, i)
        spread.append(time.perf_counter() - t)
    d = model.info.d_model
    meter = {"mean": np.zeros(d * len(args.layers)), "scale": np.ones(d * len(args.layers)),
             "coef": np.ones(d * len(args.layers)), "intercept": 0.0, "layers": args.layers, "group": "pooled"}
    row = recorder.rows[-1]
    t = time.perf_counter()
    for _ in range(100):
        meter_score(meter, row)
    score_ms = (time.perf_counter() - t) * 10
    sim.close()
    med = lambda x: float(np.median(x))  # noqa: E731
    extra_ms = (med(read) - med(bare)) * 1000
    steps = model.info.n_action_steps
    print(f"CPU: {cpu_model()}, 1 torch thread, {args.repeats} interleaved rounds, layers {args.layers}")
    print(f"new chunk {med(bare) * 1000:.1f} ms; with the recorder {med(read) * 1000:.1f} ms "
          f"(ratio {med(read) / med(bare):.3f}, {extra_ms:+.1f} ms); meter score {score_ms:.2f} ms per chunk start")
    print(f"per control step ({steps} per chunk): {(extra_ms + score_ms) / steps:+.2f} ms")
    print(f"chunk spread over {args.draws} draws (one batched pass): {med(spread) * 1000:.1f} ms "
          f"= {med(spread) / med(bare):.2f} chunks")


if __name__ == "__main__":
    main()
