"""Claim: rendering dominates a LIBERO step, so LiberoSim renders only when asked. Prints, measured in
this run (blocks interleaved so machine load hits all alike): a step without rendering, a render of
the cameras (`observation(render=True)`), a step as LeRobot's stock env does it (cameras rendered every
step), and the ratios. Also a reset (robosuite's hard reset) keeping the render context against
robosuite's own, which uploads the scene to GL again (`core/sim/render_context.py`).

    .venv/bin/python benchmarks/bench_sim.py [--size 256] [--rounds 3] [--steps 20]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from core.sim.libero import CAMERAS, MAX_STEPS, LiberoSim  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=20)
    args = ap.parse_args()

    t = time.perf_counter()
    sim = LiberoSim("libero_object", task=0, image_size=args.size, max_steps=MAX_STEPS)
    build = time.perf_counter() - t
    t = time.perf_counter()
    sim.reset()
    reset = time.perf_counter() - t
    rng = np.random.default_rng(0)
    times = {"step": [], "render": [], "stock_step": [], "reset_kept": [], "reset_robosuite": []}
    for _ in range(args.rounds):
        for keep in (True, False):
            sim._rs.keep_render_context = keep
            t = time.perf_counter()
            sim.reset()
            times["reset_kept" if keep else "reset_robosuite"].append(time.perf_counter() - t)
        sim._rs.keep_render_context = True
        for _ in range(args.steps):
            t = time.perf_counter()
            sim.step(rng.uniform(-0.3, 0.3, 7))
            sim.observation(render=False)
            times["step"].append(time.perf_counter() - t)
        for _ in range(max(2, args.steps // 5)):
            t = time.perf_counter()
            sim.observation(render=True)
            times["render"].append(time.perf_counter() - t)
        # LeRobot's stock LiberoEnv: the camera observables on, so robosuite renders at every step.
        for cam in sim.cameras:
            sim._rs.modify_observable(CAMERAS[cam], "enabled", True)
        for _ in range(max(2, args.steps // 5)):
            t = time.perf_counter()
            sim.step(rng.uniform(-0.3, 0.3, 7))
            times["stock_step"].append(time.perf_counter() - t)
        for cam in sim.cameras:
            sim._rs.modify_observable(CAMERAS[cam], "enabled", False)
    sim.close()

    ms = {k: 1000 * float(np.median(v)) for k, v in times.items()}
    print(f"LIBERO libero_object task 0, {len(sim.cameras)} cameras at {args.size}x{args.size}; build {build:.1f} s, reset {reset:.1f} s")
    print(f"step without render (+ observation(render=False)): {ms['step']:7.1f} ms  (median of {len(times['step'])})")
    print(f"render, observation(render=True):                  {ms['render']:7.1f} ms  (median of {len(times['render'])})")
    print(f"stock step, cameras rendered every step:           {ms['stock_step']:7.1f} ms  (median of {len(times['stock_step'])})")
    print(f"ratio render / step: {ms['render'] / ms['step']:.1f}x;  stock step / step: {ms['stock_step'] / ms['step']:.1f}x")
    print(f"reset keeping the render context: {ms['reset_kept'] / 1000:.2f} s, robosuite's reset (scene uploaded "
          f"again): {ms['reset_robosuite'] / 1000:.2f} s  (medians of {args.rounds}; "
          f"{ms['reset_robosuite'] / ms['reset_kept']:.1f}x)")


if __name__ == "__main__":
    main()
