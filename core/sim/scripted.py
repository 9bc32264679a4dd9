"""A scripted pick-and-place expert for LIBERO, from privileged object poses.

Supports the libero_object suite ("pick up the X and place it in the basket"): the object the sim's
instruction names (`LiberoSim.named`; the task's own object by default), or any other of its
`graspables`, is picked and the second object of interest (the basket) receives it. Actions are LIBERO's own 7-D OSC deltas:
[dx, dy, dz] scaled by the controller's 0.05 m, [drx, dry, drz] (world-frame axis-angle, 0.5 rad),
gripper -1 open / +1 close (robosuite's PandaGripper).

Phases: approach (above the object) → descend → grasp → lift → carry (above the basket) → release →
done. A grasp that does not lift the object goes back to approach (at most `retries` times).
The manner is set by `speed` (caps the commanded translation per step: 0.5 slow, 1.0 normal, 1.6 quick)
and `lift_height` (how far above its grasp point the object is carried, m). Both ranges are the ones
measured to work on libero_object task 0: below 0.15 m the can catches the basket's rim (~0.15 m
above the floor; 0/10 at 0.08, 0/2 at 0.10 and 0.12), and speed 0.5 needs ~300 steps, more than
LeRobot's 280-step budget for the suite (build the LiberoSim with max_steps=400). The expert is a
pure function of the sim state, so a deterministic sim gives deterministic demonstrations.
"""

from __future__ import annotations

import numpy as np

from core.sim.libero import LiberoSim
from core.sim.objects import object_word

POS_SCALE = 0.05  # m per unit action (robosuite OSC_POSE output_max for position)
ROT_SCALE = 0.5  # rad per unit action
BASE_SPEED = 0.6  # translation action cap at speed 1.0 (≈1.5 cm/step actual motion)
SUPPORTED_SUITES = ("libero_object",)


def _quat_xyzw_to_mat(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _mat_to_axisangle(r: np.ndarray) -> np.ndarray:
    angle = np.arccos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0))
    if angle < 1e-8:
        return np.zeros(3)
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / (2 * np.sin(angle))
    return axis * angle


class ScriptedExpert:
    def __init__(self, sim: LiberoSim, speed: float = 1.0, lift_height: float = 0.15, retries: int = 2,
                 obj: str | None = None):
        if sim.suite not in SUPPORTED_SUITES:
            raise ValueError(f"ScriptedExpert supports suites {SUPPORTED_SUITES}, not {sim.suite!r}")
        if not 0.5 <= speed <= 1.6:
            raise ValueError(f"speed={speed!r} is invalid: expected a float in [0.5, 1.6]")
        if not 0.15 <= lift_height <= 0.4:
            raise ValueError(f"lift_height={lift_height!r} is invalid: expected metres in [0.15, 0.4]")
        obj = obj or sim.named or sim.objects_of_interest[0]
        if obj not in sim.graspables:
            raise ValueError(f"obj={obj!r} is invalid: expected one of this scene's {', '.join(sim.graspables)}")
        self.sim, self.speed, self.lift_height, self.retries = sim, float(speed), float(lift_height), retries
        self.obj = obj  # carried to sim.receptacle_point()
        self.reset()

    def reset(self) -> None:
        """Forget the episode; called automatically when the sim was reset."""
        self.phase, self.tries, self._count, self._last_step = "approach", 0, 0, -1
        self._target_ori, self._grasp_z, self._hold = None, None, None

    @property
    def done(self) -> bool:
        return self.phase == "done"

    # -- geometry -----------------------------------------------------------------------------------

    def _obj_pos(self) -> np.ndarray:
        return self.sim.object_poses()[self.obj][0]

    def _move(self, target: np.ndarray, gripper: float) -> np.ndarray:
        """Proportional step towards `target`, capped by speed along a straight line; holds the
        orientation the episode started with."""
        err = (target - self.sim.eef_pos) / POS_SCALE
        cap = BASE_SPEED * self.speed
        norm = np.linalg.norm(err)
        dpos = err if norm <= cap else err * (cap / norm)
        rot = _quat_xyzw_to_mat(self.sim.eef_quat)
        drot = np.clip(_mat_to_axisangle(self._target_ori @ rot.T) / ROT_SCALE, -0.5, 0.5)
        return np.concatenate([dpos, drot, [gripper]])

    def _near(self, target: np.ndarray, tol_xy: float, tol_z: float) -> bool:
        d = target - self.sim.eef_pos
        return np.linalg.norm(d[:2]) < tol_xy and abs(d[2]) < tol_z

    # -- policy -------------------------------------------------------------------------------------

    def act(self) -> np.ndarray:
        """The next 7-D action for the sim's current state."""
        if self.sim.steps <= self._last_step:
            self.reset()
        self._last_step = self.sim.steps
        if self._target_ori is None:
            self._target_ori = _quat_xyzw_to_mat(self.sim.eef_quat)
        self._count += 1
        obj = self._obj_pos()
        carry_z = (obj[2] if self._grasp_z is None else self._grasp_z) + self.lift_height
        p = self.phase

        if p == "approach":  # above the object, at the carry height (at least 6 cm above it)
            target = np.array([obj[0], obj[1], max(carry_z, obj[2] + 0.06)])
            if self._near(target, 0.01, 0.02):
                self._go("descend")
            return self._move(target, -1.0)
        if p == "descend":
            target = obj + np.array([0.0, 0.0, 0.005])
            if self._near(target, 0.008, 0.008) or self._count > 80:
                self._grasp_z = self.sim.eef_pos[2]
                self._obj_z0 = obj[2]
                self._go("grasp")
            return self._move(target, -1.0)
        if p == "grasp":  # close in place; the gripper needs ~10 steps to close
            if self._count > 12:
                self._go("lift")
            return self._move(self._hold_pos(), 1.0)
        if p == "lift":
            target = np.array([self._hold[0], self._hold[1], carry_z])
            if self._near(target, 0.02, 0.01) or self._count > 100:
                if obj[2] - self._obj_z0 < 0.5 * self.lift_height:  # slipped: try again
                    self.tries += 1
                    self._go("approach" if self.tries <= self.retries else "done")
                else:
                    self._go("carry")
            return self._move(target, 1.0)
        if p == "carry":
            drop = self.sim.receptacle_point()
            target = np.array([drop[0], drop[1], carry_z])
            if self._near(target, 0.01, 0.02) or self._count > 200:
                self._go("release")
            return self._move(target, 1.0)
        if p == "release":
            if self._count > 10:
                self._go("done")
            return self._move(self._hold_pos(), -1.0)
        return self._move(self._hold_pos(), -1.0)  # done: stay put, open

    def _go(self, phase: str) -> None:
        self.phase, self._count = phase, 0
        self._hold = self.sim.eef_pos.copy()

    def _hold_pos(self) -> np.ndarray:
        return self._hold


def run_expert(sim: LiberoSim, init: int | None = None, obj: str | None = None, **manner) -> dict:
    """Reset `sim` (to `init` if given) and run a ScriptedExpert (on `obj`, named to the sim: success
    means that object in the basket) until success, max_steps, or the expert gives up. Returns success,
    placed, steps, mean eef displacement per step (m), max eef height overall and after the grasp (m)."""
    if obj is not None:
        sim.instruct(f"pick up the {object_word(obj)} and place it in the basket")
    sim.reset(init=init)
    expert = ScriptedExpert(sim, obj=obj, **manner)
    eef, grasped_from, idle = [sim.eef_pos], None, 0
    while not sim.done and idle < 20:
        sim.step(expert.act())
        eef.append(sim.eef_pos)
        if grasped_from is None and expert.phase == "lift":
            grasped_from = len(eef) - 1
        idle += expert.done
    eef = np.array(eef)
    after = eef[grasped_from:, 2] if grasped_from is not None else eef[:0, 2]
    return {
        "success": sim.success,
        "placed": sim.placed(),
        "steps": sim.steps,
        "mean_disp": float(np.linalg.norm(np.diff(eef, axis=0), axis=1).mean()),
        "max_height": float(eef[:, 2].max()),
        "max_height_carry": float(after.max()) if len(after) else float("nan"),
    }
