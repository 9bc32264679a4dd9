"""What-if preview: the steered and the unsteered action chunk at one observation, same noise, as two
predicted end-effector paths. The quickest way to see what an α does — no rollout.

Paths integrate the OSC delta-position actions from the current eef position: robosuite's OSC_POSE
controller clips each action to [-1, 1] and scales it to ±0.05 m per control step (`output_max`,
the same `POS_SCALE` the scripted expert uses). The result is the *commanded* path; the arm tracks it
with some lag, so the real motion is shorter, but steered vs unsteered compares like with like.
The gripper command (action[6]: −1 open, +1 close) comes with each path point.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.sim.scripted import POS_SCALE


@dataclass
class WhatIf:
    spec: str
    steered: np.ndarray  # [chunk, action_dim] actions with the spec applied
    base: np.ndarray  # [chunk, action_dim] unsteered, same noise
    steered_path: np.ndarray  # [chunk + 1, 3] eef positions, the first is the current one
    base_path: np.ndarray
    wall_s: float  # all chunks, seconds
    control_specs: list = field(default_factory=list)  # matched random controls, draw 0, 1, …
    controls: list = field(default_factory=list)  # [chunk, action_dim] actions under each control
    control_paths: list = field(default_factory=list)

    @property
    def steered_gripper(self) -> np.ndarray:
        return self.steered[:, 6]

    @property
    def base_gripper(self) -> np.ndarray:
        return self.base[:, 6]

    def divergence(self) -> float:
        """Metres between the two paths' end points (0 = the steer changes nothing here)."""
        return float(np.linalg.norm(self.steered_path[-1] - self.base_path[-1]))

    def control_divergences(self) -> list[float]:
        """The same distance for each matched random control: how far a random steer of the same
        size moves the path here (a steer is specific only if it moves it further)."""
        return [float(np.linalg.norm(p[-1] - self.base_path[-1])) for p in self.control_paths]


def eef_path(actions: np.ndarray, eef_pos, scale: float = POS_SCALE) -> np.ndarray:
    """[chunk + 1, 3] commanded eef positions from OSC delta actions [chunk, ≥3]."""
    d = np.clip(np.asarray(actions, float)[:, :3], -1.0, 1.0) * scale
    return np.vstack([np.asarray(eef_pos, float)[None], np.asarray(eef_pos, float) + np.cumsum(d, axis=0)])


def preview(model, obs: dict, eef_pos, spec: str, noise_seed: int = 0, step: int | None = None,
            base: np.ndarray | None = None, control_draws: int = 0) -> WhatIf:
    """Both chunks at `obs` (a LeRobot observation from core.sim) under the same noise. `step` is the
    control step the steer's window sees (None = inside every window). A prompt steer changes the
    instruction of the steered chunk only. `base`: the unsteered chunk of an earlier preview at the
    same observation and noise seed (it does not depend on the spec), so moving an α costs one chunk.
    `control_draws` > 0: also the spec's matched random control (core.steering.spec.matched_control),
    draws 0…n−1, one chunk each, same noise."""
    import time

    from core.models.hooks import chunk_noise
    from core.steering.apply import apply_steers, steered_instruction, steered_observation
    from core.steering.spec import format_spec, matched_controls, parse_spec

    steers = parse_spec(spec)
    control_specs = matched_controls(steers, control_draws)
    spec = format_spec(steers)
    noise = chunk_noise(model, noise_seed)  # None for a model that does not denoise

    def fresh():
        return None if noise is None else noise.clone()
    task = obs["task"][0] if isinstance(obs.get("task"), (list, tuple)) else obs.get("task", "")
    t0 = time.perf_counter()
    if base is None:
        base = model.predict_chunk(dict(obs), step=step, noise=fresh())

    def chunk(st):
        with apply_steers(model, st):
            seen = steered_observation(dict(obs), st)
            return model.predict_chunk(dict(seen, task=[steered_instruction(task, st)]), step=step, noise=fresh())

    steered = chunk(steers)
    controls = [chunk(parse_spec(c)) for c in control_specs]
    wall = time.perf_counter() - t0
    return WhatIf(spec, steered, base, eef_path(steered, eef_pos), eef_path(base, eef_pos), wall, control_specs,
                  controls, [eef_path(c, eef_pos) for c in controls])
