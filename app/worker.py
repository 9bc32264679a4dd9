"""The rollout worker: one thread that owns the LIBERO env and runs every rollout, off the UI thread.

Why one thread: the env's offscreen GL context renders only in the thread that created it, so env
creation, reset, stepping and rendering all happen here. The UI talks to it through `submit()` (a job
queue) and `stop()` (an Event that `run_rollout` checks every control step, so a stop lands within one
step plus at most one chunk computation).

Live steering: rollouts run with `steers=()` and the worker attaches the hooks itself (`LiveSteers`),
re-reading the UI's spec at every action-chunk boundary — so an α moved mid-rollout takes effect at the
next chunk, and each change is logged as (step, spec).
"""

from __future__ import annotations

import functools
import queue
import threading
import time
import traceback
from contextlib import ExitStack
from dataclasses import dataclass, field
from typing import Callable

import numpy as np


class LiveSteers:
    """Hooks for the current spec on `model`; `update(spec)` swaps them (call between chunks)."""

    def __init__(self, model):
        self.model, self.spec, self._stack = model, None, ExitStack()
        self.sae_edits = []  # SaeEdit hooks recording latents, for co-activation
        self.history: list[tuple[int, str]] = []

    def update(self, spec: str, step: int = 0) -> bool:
        if spec == self.spec:
            return False
        from core.sae.intervene import sae_hooks
        from core.steering.apply import steer_hooks
        from core.steering.spec import SaeSteer, parse_spec

        steers = parse_spec(spec)
        hooks, edits = [], []
        for s in steers:  # build all first: a bad spec raises before the old hooks go
            if isinstance(s, SaeSteer):
                h = sae_hooks(self.model, s, record=True)
                edits += [fn for _, fn in h]
                hooks += h
            else:
                hooks += steer_hooks(self.model, [s])
        self.close()
        self._stack.enter_context(self.model.hooks(hooks))
        self.spec, self.sae_edits = spec, edits
        self.history.append((step, spec))
        return True

    def latents(self):
        """(z_steered, z_base) [N, d_sae] at the last token of every recorded fire, or None."""
        import torch

        recs = [r for e in self.sae_edits for r in e.records]
        if not recs:
            return None
        return torch.cat([r["z_edit"] for r in recs]), torch.cat([r["z"] for r in recs])

    def close(self) -> None:
        self._stack.close()
        self._stack = ExitStack()
        self.spec = None


@dataclass
class Job:
    kind: str  # "load" | "rollout"
    params: dict = field(default_factory=dict)  # load: suite/task/init/seed; rollout: see run()
    done: Callable | None = None  # done(result or None, error str or None), called in the worker


class RolloutWorker:
    """Owns the model's use and the sim. Callbacks run in the worker thread: keep them quick."""

    def __init__(self, model, sim_factory: Callable[..., object] | None = None):
        self.model = model
        self.sim_factory = sim_factory or functools.partial(_libero_sim, model.info)
        self.sim = None
        self.sim_params: dict = {}
        self.stop_event = threading.Event()
        self.busy = threading.Event()
        self._jobs: queue.Queue = queue.Queue()
        self.on_sim: list[Callable] = []  # on_sim(sim) after a (re)load
        self.thread = threading.Thread(target=self._main, name="rollout-worker", daemon=True)
        self.thread.start()

    # -- UI side ----------------------------------------------------------------------------------
    def submit(self, job: Job) -> None:
        self._jobs.put(job)

    def load(self, done=None, **params) -> None:
        self.submit(Job("load", params, done))

    def rollout(self, done=None, **params) -> None:
        self.stop_event.clear()
        self.submit(Job("rollout", params, done))

    def stop(self) -> None:
        self.stop_event.set()
        # Drop queued rollouts too: "stop" means stop everything this click started.
        try:
            while True:
                job = self._jobs.get_nowait()
                if job.kind == "load":
                    self._jobs.put(job)
                    break
        except queue.Empty:
            pass

    def shutdown(self, timeout: float = 5.0) -> None:
        self.stop_event.set()
        self._jobs.put(None)
        self.thread.join(timeout)

    # -- worker side ------------------------------------------------------------------------------
    def _main(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                break
            self.busy.set()
            result, error = None, None
            try:
                result = self._load(**job.params) if job.kind == "load" else self.run(**job.params)
            except Exception as e:  # the UI shows it; the worker lives on
                error = f"{type(e).__name__}: {e}"
                traceback.print_exc()
            finally:
                self.busy.clear()
            if job.done:
                try:
                    job.done(result, error)
                except Exception:
                    traceback.print_exc()
        if self.sim is not None:
            self.sim.close()

    def _load(self, **params):
        if self.sim is not None and params == self.sim_params:
            return self.sim
        if self.sim is not None:
            self.sim.close()
            self.sim = None
        self.sim = self.sim_factory(**params)
        self.sim_params = dict(params)
        for cb in self.on_sim:
            cb(self.sim)
        return self.sim

    def run(self, spec_fn: Callable[[], str], steps: int = 100, seed: int = 0, init: int | None = None,
            instruction: str | None = None, on_step: Callable | None = None, rollout_id: str = "",
            record_frames: bool = True):
        """One rollout in this thread with live steering. `spec_fn()` is read at every chunk start;
        `on_step(rec, poses, frame_or_None, live)` after each step. Returns (Rollout, extras)."""
        from core.experiments.rollout import run_rollout
        from core.steering.apply import steered_instruction

        if self.sim is None:
            raise RuntimeError("no simulator loaded yet")
        live = LiveSteers(self.model)
        spec0 = spec_fn()
        live.update(spec0, 0)
        base = instruction or self.sim.instruction
        frames: list[np.ndarray] = []
        t0 = time.perf_counter()

        def step_cb(rec, poses):
            frame = None
            if rec["chunk_start"] and (record_frames or on_step):
                frame = policy_frame(self.sim)
                if record_frames and frame is not None:
                    frames.append(frame)
            if on_step:
                on_step(rec, poses, frame, live)
            if self.model.needs_new_chunk() and not self.stop_event.is_set():
                live.update(spec_fn(), rec["step"] + 1)  # next chunk sees the current UI state

        try:
            ro = run_rollout(self.model, self.sim, (), steps=steps, instruction=steered_instruction(base, spec0),
                             seed=seed, init=init, on_step=step_cb, stop_event=self.stop_event,
                             rollout_id=rollout_id)
        finally:
            live.close()
        ro.spec = spec0
        extras = dict(spec_history=live.history, frames=frames, latents=live.latents(),
                      base_instruction=base, wall_s=time.perf_counter() - t0, sim=dict(self.sim_params))
        return ro, extras


def policy_frame(sim) -> np.ndarray | None:
    """The last rendered policy camera image, upright uint8 HWC (no new render)."""
    try:
        obs = sim.observation(render=False)
    except Exception:
        return None
    key = next((k for k in obs if k.startswith("observation.images.")), None)
    if key is None:
        return None
    img = obs[key][0].permute(1, 2, 0).numpy()
    return np.round(np.clip(img, 0, 1) * 255).astype(np.uint8)


def _libero_sim(info, suite="libero_object", task=0, init=0, seed=0, image_size=None):
    from core.sim.libero import policy_sim

    return policy_sim(info, suite, task, init, seed, image_size=image_size)
