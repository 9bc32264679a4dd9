"""The observations an analysis runs on (attribution, saliency, directions): recorded frames from LeRobot
datasets, frames of the policy's own closed-loop rollouts on the embedded task, or synthetic ones.
Here, not in core/analysis/, because rollouts are an experiment: analysis takes frames, it does not run them.
"""

from __future__ import annotations

import json
import random
import threading
import time

import numpy as np

from core.paths import ASSETS

FRAME_EVERY = 16  # rollout frames: one every 2 chunks of the embedded policy (n_action_steps 8)
FRAMES_PER_ROLLOUT = 8


def gather_frames(model, n: int, dataset=None, seed: int = 0, synthetic: bool = False, log=None) -> list[dict]:
    """n observations to attribute on: recorded frames from LeRobot datasets (`dataset`: a dir or a
    list, shuffled with `seed`), else frames of the policy's own closed-loop rollouts on the embedded
    task (one every FRAME_EVERY steps, FRAMES_PER_ROLLOUT per rollout, one init state per rollout),
    or with `synthetic` the model's synthetic observations (fast, off-distribution: for tests)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"frames={n!r}: expected an int >= 1")
    task = json.loads((ASSETS / "embedded_task.json").read_text())
    if dataset:
        from core.sae.collect import dataset_observations

        roots = [dataset] if isinstance(dataset, (str, bytes)) or not hasattr(dataset, "__iter__") else list(dataset)
        obs = dataset_observations(roots)
        if len(obs) < n:
            raise ValueError(f"frames={n}: the dataset(s) {[str(r) for r in roots]} hold only {len(obs)} usable frames")
        random.Random(seed).shuffle(obs)
        return obs[:n]
    if synthetic:
        from core.sae.collect import observations_for

        return observations_for(model, [task["instruction"]] * n, seed=seed)
    return _rollout_frames(model, n, task, seed, log or (lambda s: None))


def _rollout_frames(model, n: int, task: dict, seed: int, log) -> list[dict]:
    from core.experiments.rollout import run_rollout
    from core.sim.libero import policy_sim

    steps = FRAME_EVERY * FRAMES_PER_ROLLOUT
    frames: list[dict] = []
    done = threading.Event()  # ends the last rollout as soon as it has given its frames
    sim = policy_sim(model.info, task["suite"], task["task"], init=0, seed=seed, max_steps=steps)
    try:
        k = 0
        while len(frames) < n:
            t0 = time.perf_counter()

            def grab(rec, _poses):
                if (rec["step"] + 1) % FRAME_EVERY == 0 and len(frames) < n and not rec["success_so_far"]:
                    frames.append(sim.observation(render=True))
                    if len(frames) >= n:
                        done.set()

            r = run_rollout(model, sim, steps=steps, seed=seed + k, record_poses=False, on_step=grab,
                            stop_event=done, init=k % sim.n_inits)
            log(f"[frames] rollout {k} (init {k % sim.n_inits}): {r.metrics['steps']} steps, "
                f"{len(frames)}/{n} frames ({time.perf_counter() - t0:.0f} s)")
            k += 1
            if k > 4 * n:  # every rollout ended before its first frame
                raise RuntimeError(f"rollouts keep ending before step {FRAME_EVERY}: no frames to attribute on")
    finally:
        sim.close()
    return frames
