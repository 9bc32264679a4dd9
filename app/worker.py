"""The rollout worker: one thread that owns the LIBERO env and runs every rollout, off the UI thread.

Why one thread: the env's offscreen GL context renders only in the thread that created it, so env
creation, reset, stepping and rendering all happen here. The UI talks to it through `submit()` (a job
queue) and `stop()` (an Event that `run_rollout` checks every control step, so a stop lands within one
step plus at most one chunk computation).

Live steering: rollouts run core's one rollout loop with a `LiveSteers` (core.steering.live) that reads
the UI's spec at every chunk start — so an α moved mid-rollout takes effect at the next chunk, the
`target:` controller is fed exactly as in `vlalens rollout`, and each change is logged as (step, spec).

Side jobs (`side(key, fn, done)`: the what-if preview, the effect list) need the model and the sim too,
so they run here as well: between jobs when idle, and *between two control steps* of a running rollout
(with the live hooks taken off meanwhile), so a preview never waits for a rollout to end. Only the
latest request per key runs: dragging a slider queues one preview, not one per pixel.
"""

from __future__ import annotations

import functools
import queue
import threading
import time
import traceback
from dataclasses import dataclass, field
from typing import Callable

import numpy as np


@dataclass
class Job:
    kind: str  # "load" | "rollout" | "call" | "side"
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
        self._sides: dict[str, tuple[Callable, Callable | None]] = {}  # key -> latest (fn, done)
        self._sides_lock = threading.Lock()
        self._live = None  # the running rollout's hooks (side jobs suspend them)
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

    def call(self, fn: Callable, done=None) -> None:
        """Run `fn(worker)` in the worker thread: an experiment of several rollouts (core compare, the
        multiplier sweep) that must use this thread's sim; `stop()` ends it like a rollout."""
        self.stop_event.clear()
        self.submit(Job("call", dict(fn=fn), done))

    def side(self, key: str, fn: Callable, done: Callable | None = None) -> None:
        """A quick side job: `fn(worker)` in the worker thread (between control steps if a rollout
        runs), then `done(result, error)`. A newer one with the same key replaces one not yet started."""
        with self._sides_lock:
            fresh = key not in self._sides
            self._sides[key] = (fn, done)
        if fresh:
            self.submit(Job("side", {"key": key}))

    def running(self) -> bool:
        """A job runs (busy) or a rollout or experiment waits in the queue: something a stop can end."""
        return self.busy.is_set() or any(j is not None and j.kind in ("rollout", "call") for j in list(self._jobs.queue))

    def stop(self) -> list[Job]:
        """End the running rollout or experiment and drop the queued ones (returned, never started: the
        caller tells their `done`). Loads and side jobs stay queued."""
        self.stop_event.set()
        # Drop queued rollouts too: "stop" means stop everything this click started.
        dropped, kept = [], []
        try:
            while True:
                job = self._jobs.get_nowait()
                (kept if job is None or job.kind in ("load", "side") else dropped).append(job)
        except queue.Empty:
            pass
        for job in kept:  # in their order
            self._jobs.put(job)
        return dropped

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
            if job.kind == "side":
                self.run_sides(job.params["key"])
                continue
            self.busy.set()
            result, error = None, None
            try:
                if job.kind == "call":
                    result = job.params["fn"](self)
                else:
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

    def run_sides(self, key: str | None = None) -> int:
        """Run the pending side job for `key` (None: all of them) now, in this thread; returns how many."""
        n = 0
        for k in [key] if key is not None else list(self._sides):
            with self._sides_lock:
                item = self._sides.pop(k, None)
            if item is None:
                continue
            fn, done = item
            result, error = None, None
            try:
                if self._live is not None:
                    with self._live.suspended():
                        result = fn(self)
                else:
                    result = fn(self)
            except Exception as e:
                error = f"{type(e).__name__}: {e}"
                traceback.print_exc()
            n += 1
            if done:
                try:
                    done(result, error)
                except Exception:
                    traceback.print_exc()
        return n

    def observation(self) -> dict:
        """The sim's current observation (state now, images from the last render): what the policy
        would read if it replanned at this step."""
        if self.sim is None:
            raise RuntimeError("no simulator loaded yet")
        return self.sim.observation(render=False)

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
            record_frames: bool = True, execution: str = "sync", meter: dict | None = None,
            stop_at_success: bool = True):
        """One rollout in this thread with live steering. `spec_fn()` is read at every chunk start;
        `on_step(rec, poses, frame_or_None, live)` after each step. `meter`: a saved failure meter
        (core.analysis.failure.load_meter) read at every chunk start: rec gains `failure_risk` and
        `failure_alarm`. Returns (Rollout, extras)."""
        from contextlib import nullcontext

        from core.analysis.failure import LiveMeter

        from core.experiments.rollout import run_rollout
        from core.steering.live import LiveSteers

        if self.sim is None:
            raise RuntimeError("no simulator loaded yet")
        live = LiveSteers(self.model, spec_fn=spec_fn, record=True)
        frames: list[np.ndarray] = []
        t0 = time.perf_counter()

        watch = LiveMeter(meter, self.model, self.sim) if meter is not None else None

        def step_cb(rec, poses):
            if watch is not None:
                now = watch.read(rec["step"], rec["chunk_start"])
                rec.update(failure_risk=now["risk"], failure_alarm=now["alarm"], failure_tau=now["tau"])
            frame = None
            if rec["chunk_start"] and (record_frames or on_step):
                frame = policy_frame(self.sim)
                if record_frames and frame is not None:
                    frames.append(frame)
            if on_step:
                on_step(rec, poses, frame, live)
            if self._sides:
                self.run_sides()

        self._live = live
        try:
            with watch if watch is not None else nullcontext():
                ro = run_rollout(self.model, self.sim, steps=steps, instruction=instruction, seed=seed, init=init,
                                 on_step=step_cb, stop_event=self.stop_event, rollout_id=rollout_id, live=live,
                                 execution=execution, stop_at_success=stop_at_success)
        finally:
            self._live = None
        extras = dict(spec_history=ro.spec_history, frames=frames, latents=live.latents(),
                      base_instruction=self.sim.instruction, note=ro.note, wall_s=time.perf_counter() - t0, sim=dict(self.sim_params))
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
    from core.sim.libero import MAX_STEPS, policy_sim

    # The steps box is the limit, as `vlalens rollout --steps` (not the suite's LIBERO evaluation horizon)
    return policy_sim(info, suite, task, init, seed, max_steps=MAX_STEPS, image_size=image_size)
