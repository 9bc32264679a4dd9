"""Closed-loop rollouts: policy ↔ LIBERO for N control steps (or until success), with per-step records.

Step k's record is the state *after* action k was applied (t = (k+1)·dt); the initial state (after
reset) is kept apart and counts for displacement and height. Camera images are rendered only when the
policy is about to compute a new chunk: renders are 5–15× a physics step and queued actions never
look at them.

Determinism: torch (flow-matching noise) and numpy are seeded from the rollout seed and the env is
reset with it, so the same seed + init + steer replays bit for bit on the same machine at the same
torch thread count (tested for no steer, α = 0 and an SAE vector steer). Across machines only the
weights, versions and CPU recorded in `Rollout.provenance` say whether two rollouts can be compared.
"""

from __future__ import annotations

import threading
import time
from contextlib import closing, nullcontext
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from core.models.hooks import RolloutStopped
from core.sim.libero import CONTROL_HZ, MAX_STEPS
from core.sim.objects import object_word
from core.steering.live import LiveSteers
from core.steering.spec import as_steers


@dataclass
class SimParams:
    suite: str = "libero_object"
    task: int = 0
    init: int = 0
    seed: int = 0


@dataclass
class Rollout:
    rollout_id: str
    metrics: dict  # mean_disp, max_height, success, steps, open_steps, closed_steps, open_ratio, named, placed, wall_s
    steps: "pd.DataFrame"  # one row per control step (DESIGN.md per-step schema)  # noqa: F821
    poses: "pd.DataFrame | None"  # rollout_id, step, body, px..pz, qw..qz; step -1 = initial state  # noqa: F821
    fired: dict[str, int]  # hook point -> times it fired during the rollout
    instruction: str = ""
    spec: str = "none"
    stopped: bool = False  # stop_event ended it early
    timing: dict = field(default_factory=dict)  # seconds in env / policy / total (for the benchmark)
    provenance: dict = field(default_factory=dict)  # weights hashes, versions, threads, CPU (provenance.py)
    resolved: str = "none"  # the spec with random draws and concept look-ups replaced by their neurons
    spec_history: list = field(default_factory=list)  # (step, spec) at every change of a live spec; [(0, spec)]
    note: str = ""  # what the user should know about the instruction (an object the scene lacks)


def gripper_counts(gripper_cmd) -> tuple[int, int, float]:
    """(open steps, closed steps, open_ratio) of gripper commands (LIBERO: < 0 opens, >= 0 closes);
    open_ratio = open / closed (seed A, Fig. 3), inf if never closed. The live metrics panel uses it too."""
    cmd = np.asarray(gripper_cmd, dtype=np.float64)
    open_steps, closed_steps = int((cmd < 0).sum()), int((cmd >= 0).sum())
    return open_steps, closed_steps, open_steps / closed_steps if closed_steps else float("inf")


def rollout_metrics(eef: np.ndarray, gripper_cmd: np.ndarray, success: bool) -> dict:
    """Metrics of one trajectory. eef: [N+1, 3] positions incl. the initial one; gripper_cmd: [N]
    (LIBERO: < 0 opens, > 0 closes). mean_disp = mean ‖Δeef‖ per step (seed B's speed proxy);
    max_height = max eef z; open_ratio = open steps / closed steps (seed A, Fig. 3; inf if never closed)."""
    eef = np.asarray(eef, dtype=np.float64)
    cmd = np.asarray(gripper_cmd, dtype=np.float64)
    if eef.ndim != 2 or eef.shape[1] != 3 or len(eef) != len(cmd) + 1 or len(cmd) < 1:
        raise ValueError(f"eef must be [N+1, 3] and gripper_cmd [N] with N >= 1; got {eef.shape}, {cmd.shape}")
    disp = np.linalg.norm(np.diff(eef, axis=0), axis=1)
    open_steps, closed_steps, ratio = gripper_counts(cmd)
    return dict(mean_disp=float(disp.mean()), max_height=float(eef[:, 2].max()), success=bool(success),
                steps=len(cmd), open_steps=open_steps, closed_steps=closed_steps, open_ratio=ratio)


class GraspMeter:
    """Where a pick goes wrong, from the simulator's pose of the named object (an evaluation-only read, never a
    policy input): `object_lift`, its highest rise above where it started (m: a failed rollout that lifted it
    dropped it, one that did not missed the grasp); `close_offset` and `close_height`, the gripper's horizontal
    distance from it and its height above the object's origin when the gripper is first told to close (m).
    All null without a named movable object (a task whose goal is a fixture, a drawer say, has none); the
    close ones also when the gripper never closes."""

    def __init__(self, sim, named: str | None):
        poses = sim.object_poses()
        self.sim, self.named = sim, named if named in poses else None
        self.z0 = self.top = poses[named][0][2] if self.named else None
        self.close_offset = self.close_height = None

    def step(self, eef: np.ndarray, gripper_cmd: float) -> None:
        if self.named is None:
            return
        at = self.sim.object_poses()[self.named][0]
        self.top = max(self.top, float(at[2]))
        if self.close_offset is None and gripper_cmd > 0:
            self.close_offset = float(np.hypot(*(np.asarray(eef[:2]) - at[:2])))
            self.close_height = float(eef[2] - at[2])

    def metrics(self) -> dict:
        return {"object_lift": None if self.named is None else float(self.top - self.z0),
                "close_offset": self.close_offset, "close_height": self.close_height}


def _check_args(steps, seed, on_step, stop_event):
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"steps={steps!r} is invalid: expected an int >= 1")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**32:
        raise ValueError(f"seed={seed!r} is invalid: expected an int in [0, 2**32)")
    if on_step is not None and not callable(on_step):
        raise ValueError(f"on_step={on_step!r} is not callable")
    if stop_event is not None and not hasattr(stop_event, "is_set"):
        raise ValueError("stop_event must be a threading.Event (or have is_set())")


def _poses_rows(poses: dict, step: int) -> list[tuple]:
    return [(step, name, *p, *q) for name, (p, q) in poses.items()]


def run_rollout(model, sim_or_params, steers=(), steps: int = 300, instruction: str | None = None,
                seed: int = 0, record_poses: bool = True, on_step: Callable | None = None,
                stop_event: threading.Event | None = None, rollout_id: str = "", init: int | None = None,
                live: LiveSteers | None = None, execution: str = "sync",
                on_chunk: Callable | None = None, stop_at_success: bool = True) -> Rollout:
    """Run `model` closed loop in a LiberoSim (or build one from SimParams/dict in this thread and close
    it after). A given sim is reset to `init` (default: its current init) with `seed`. `steers`: a spec
    string or parsed steers; or `live`: a LiveSteers whose spec is re-read at every chunk start (the
    dashboard's: α moved mid-rollout takes effect at the next chunk; a prompt steer's text too). Stops
    after `steps` steps, on success (unless `stop_at_success` is False: a demo that runs on until stopped;
    success stays latched), at the sim's max_steps, or within one step of `stop_event.set()`.
    `on_step(record, poses)` is called after every step (`record["final"]`: the last one, unless a stop
    ends the rollout first); `on_chunk(obs, step)` at every chunk start, with
    the observation the chunk was computed from, once the step's action is known and with the steers on (a
    reader that runs more passes, e.g. core.analysis.failure.ChunkSpread). `instruction` (default: the task's own) says which
    object is the goal: success means the object it names is in the receptacle (metrics `named`, `placed`).
    `execution`: "sync" (a chunk computed, then executed: every study's) or "async" (the next chunk computed
    while the current one executes, core.experiments.async_chunks; labelled in metrics and provenance)."""
    _check_args(steps, seed, on_step, stop_event)
    if execution not in ("sync", "async"):
        raise ValueError(f"execution={execution!r} is invalid: expected 'sync' or 'async'")
    if live is None:
        live = LiveSteers(model, steers)
    elif as_steers(steers):
        raise ValueError("give steers or live, not both: a LiveSteers carries its own spec")
    live.prepare()  # a bad layer, neuron or SAE fails here, before a simulator is built

    own_sim = not hasattr(sim_or_params, "step")
    if own_sim:
        from core.sim.libero import policy_sim

        p = sim_or_params if isinstance(sim_or_params, SimParams) else SimParams(**dict(sim_or_params or {}))
        sim = policy_sim(model.info, p.suite, p.task, p.init if init is None else init, seed=seed,
                         max_steps=min(steps, MAX_STEPS))
    else:
        sim = sim_or_params
        sim.reset(init=init, seed=seed)
    try:
        return _loop(model, sim, live, steps, instruction, seed, record_poses, on_step, stop_event, rollout_id,
                     execution, on_chunk, stop_at_success)
    finally:
        live.close()
        if own_sim:
            sim.close()


def _loop(model, sim, live, steps, instruction, seed, record_poses, on_step, stop_event, rollout_id,
          execution="sync", on_chunk=None, stop_at_success=True) -> Rollout:
    import pandas as pd
    import torch

    from core.experiments.async_chunks import AsyncChunks
    from core.steering.apply import steered_instruction, steered_observation

    t_start = time.perf_counter()
    named = sim.instruct(instruction)  # None: the task's own instruction and goal
    base = sim.instruction
    note = instruction_note(sim, base)
    n = min(steps, sim.max_steps - sim.steps)
    if n < 1:
        raise ValueError(f"the sim's episode is over (max_steps={sim.max_steps}); reset it first")
    # Global RNGs: SmolVLA draws its flow-matching noise from torch's default generator.
    torch.manual_seed(seed)
    np.random.seed(seed)
    model.reset()
    model.reset_counts()

    eef = [sim.eef_pos]
    cols: dict[str, list] = {k: [] for k in ("step", "t", "gripper_open", "gripper_cmd", "success_so_far",
                                             "chunk_start", "hooks_fired", "alpha")}
    actions, qpos = [], []
    grasp = GraspMeter(sim, named)
    pose_rows = _poses_rows(sim.body_poses(), -1) if record_poses else []
    t_env = t_policy = 0.0
    stopped = False
    fired_total = 0
    instr = first_instr = None
    runner = AsyncChunks(model, model.info.chunk_size, lock=live.busy) if execution == "async" else None
    # closing: a chunk still being computed finishes before the steers' hooks go
    with model.interruptible(stop_event), closing(runner) if runner else nullcontext():
        for k in range(n):
            if stop_event is not None and stop_event.is_set():
                stopped = True
                break
            chunk = runner.wants_observation(k) if runner else bool(model.needs_new_chunk())
            if chunk:
                live.at_chunk(k, eef, actions)  # the spec now (re-read live), its controllers' α from the steps so far
                instr = steered_instruction(base, live.steers)
                first_instr = first_instr or instr
            t0 = time.perf_counter()
            obs = steered_observation(sim.observation(render=chunk), live.steers)
            obs["task"] = [instr]
            t1 = time.perf_counter()
            try:
                noise = live.start_noise(obs, k) if chunk else None  # a controller's twin pass, when one asks
                if runner is None:
                    action = model.select_action(obs, step=k, noise=noise)
                else:
                    if chunk:
                        runner.submit(obs, k, noise)
                    action = runner.action(k)
            except RolloutStopped:  # stop pressed while a chunk was being computed
                stopped = True
                break
            t2 = time.perf_counter()
            sim.step(action)
            t3 = time.perf_counter()
            t_env += (t1 - t0) + (t3 - t2)
            t_policy += t2 - t1
            if chunk and on_chunk is not None:  # outside both timings: a reader's cost is its own
                with live.quiet(k):  # steered, counting nothing; async: after the background chunk
                    on_chunk(obs, k)

            fired_now = sum(model.fired().values())
            pos = sim.eef_pos
            eef.append(pos)
            actions.append(np.asarray(action, dtype=np.float64))
            qpos.append(sim.qpos)
            grasp.step(pos, action[6])
            for key, val in (("step", k), ("t", (k + 1) / CONTROL_HZ), ("gripper_open", sim.gripper_opening),
                             ("gripper_cmd", float(action[6])), ("success_so_far", bool(sim.success)),
                             ("chunk_start", chunk), ("hooks_fired", fired_now - fired_total),
                             ("alpha", live.alpha)):
                cols[key].append(val)
            fired_total = fired_now
            poses = sim.body_poses() if (record_poses or on_step is not None) else None
            if record_poses:
                pose_rows += _poses_rows(poses, k)
            if on_step is not None:
                rec = {key: v[-1] for key, v in cols.items()}
                rec.update(rollout_id=rollout_id, eef_x=pos[0], eef_y=pos[1], eef_z=pos[2],
                           final=k == n - 1 or (sim.success and stop_at_success),  # the rollout ends here
                           **{f"action_{i}": float(a) for i, a in enumerate(action)})
                on_step(rec, poses)
            if sim.success and stop_at_success:
                break
    if not actions:
        raise RolloutStopped("the rollout was stopped before its first step")
    if all(np.isnan(cols["alpha"])):
        del cols["alpha"]  # no controller ran: the column would say nothing

    eef_arr = np.array(eef)
    act = np.array(actions)
    table = {"rollout_id": rollout_id, **cols}
    table.update({f"eef_{c}": eef_arr[1:, i] for i, c in enumerate("xyz")})
    table.update({f"action_{i}": act[:, i] for i in range(act.shape[1])})
    qp = np.array(qpos)
    table.update({f"qpos_{i}": qp[:, i] for i in range(qp.shape[1])})
    steps_df = pd.DataFrame(table)
    poses_df = None
    if record_poses:
        poses_df = pd.DataFrame(pose_rows, columns=["step", "body", "px", "py", "pz", "qw", "qx", "qy", "qz"])
        poses_df.insert(0, "rollout_id", rollout_id)
    metrics = rollout_metrics(eef_arr, act[:, 6], sim.success)
    metrics.update(named=named, placed=sim.placed(), execution=runner.label if runner else "sync", **grasp.metrics())
    if not stop_at_success:  # labelled: its steps (and so its means) run on past the success
        metrics["stop_at_success"] = False
    if runner is not None:
        metrics.update(async_chunks=runner.chunks, async_stalls=runner.stalls)
    wall = time.perf_counter() - t_start
    metrics["wall_s"] = wall
    for c in live.controllers:
        metrics.update(c.summary())
    from core.experiments.provenance import provenance

    used = list(live.used.values())
    first_spec = live.history[0][1] if live.history else "none"
    return Rollout(rollout_id, metrics, steps_df, poses_df, model.fired(), first_instr, first_spec, stopped,
                   timing=dict(env_s=t_env, policy_s=t_policy, total_s=wall, steps=len(actions)),
                   provenance={**provenance(model, used), "execution": metrics["execution"]}, resolved=live.resolved[0],
                   spec_history=list(live.history), note=note)


def instruction_note(sim, text: str) -> str:
    """One line when `text` names no object of the sim's scene (empty when it names one)."""
    if sim.named is not None:
        return ""
    absent = sim.absent_word(text)
    what = f"names {absent!r}, which this scene lacks" if absent else "names none of this scene's objects"
    return (f"the instruction {what} (its objects: {', '.join(object_word(o) for o in sim.graspables)}); "
            f"the rollout runs, and success stays False")
