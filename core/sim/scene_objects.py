"""The objects of a LIBERO scene as a LiberoSim sees them: which one the instruction names, which one is
in the receptacle (LIBERO's own `In` predicate), whether the goal is achieved, and where they are
(privileged state: for the scripted expert, the old embedded policy and evaluation, never a policy's input
unless its features ask for it).

A mixin of `core.sim.libero.LiberoSim`: it reads the sim's robosuite env (`_rs`, `_env`), its MuJoCo data,
the end effector and the instruction."""

from __future__ import annotations

import numpy as np

from core.sim.objects import GROCERIES, named_word, object_word


class SceneObjects:
    def instruct(self, text: str | None) -> str | None:
        """Set the episode's instruction (None: the task's own). Success then means the object it names
        (`named`, found among `graspables` by `object_word`) is in the receptacle; an instruction naming
        no object of this scene leaves `named` None and success False (see `absent_word`). Returns `named`."""
        self._instruction = text
        own = text is None or text == self.task_instruction
        words = {object_word(o): o for o in self.graspables}
        self.named = self.objects_of_interest[0] if own else words.get(named_word(text, words))
        return self.named

    def absent_word(self, text: str) -> str | None:
        """The libero_object grocery `text` names that this scene lacks ('ketchup'), else None."""
        word = named_word(text, [object_word(g) for g in GROCERIES])
        return None if word is None or word in {object_word(o) for o in self.graspables} else word

    @property
    def graspables(self) -> list[str]:
        """The scene's movable objects but the receptacle, in the BDDL file's order: the objects an
        instruction can name."""
        receptacle = self.objects_of_interest[1:2]
        return [n for n in self._rs.objects_dict if n not in receptacle]

    def placed(self) -> str | None:
        """The object in the receptacle now (LIBERO's own `In` predicate): the named one when it is there,
        else the first other one, else None (also in suites whose receptacle has no contain region)."""
        if self._region() is None:
            return None
        inside = [o for o in self.graspables if self._inside(o)]
        return self.named if self.named in inside else (inside[0] if inside else None)

    def _region(self):
        receptacle = self.objects_of_interest[1:2]
        return self._rs.object_states_dict.get(f"{receptacle[0]}_contain_region") if receptacle else None

    def _inside(self, obj: str) -> bool:
        from libero.libero.envs.predicates import eval_predicate_fn

        return bool(eval_predicate_fn("in", self._rs.object_states_dict[obj], self._region()))

    def _achieved(self) -> bool:
        # The task's own goal by the task's own check, unless an instruction names another object of a
        # pick-and-place scene (libero_object): then that object in the receptacle.
        if self._instruction is None or self.suite != "libero_object":
            return bool(self._env._env.check_success())
        return self.named is not None and self._inside(self.named)

    @property
    def objects_of_interest(self) -> list[str]:
        """The objects the task's goal is about (from its BDDL file), e.g. ['alphabet_soup_1', 'basket_1']."""
        return list(self._rs.obj_of_interest)

    def receptacle_point(self) -> np.ndarray:
        """Where the second object of interest receives the first: the centre of its contain region
        (a site in LIBERO's basket), else its body position. (3,)"""
        name = self.objects_of_interest[1]
        try:
            return self.mj_data.site(f"{name}_contain_region").xpos.copy()
        except KeyError:
            return self.object_poses()[name][0]

    # Relative, not absolute, positions: near the grasp the action is a small function of a small
    # offset, which the embedded expert reads far more precisely through the frozen VLM (measured:
    # 18 % success with absolute positions, issue 5).
    ENVIRONMENT_STATE = ("object_minus_eef_xyz", "receptacle_minus_eef_xyz")

    def environment_state(self) -> np.ndarray:
        """Privileged state for the embedded policy (layout ENVIRONMENT_STATE): the object to move and
        the receptacle's contain point, each relative to the end effector, (6,) float32."""
        obj = self.object_poses()[self.objects_of_interest[0]][0]
        eef = self.eef_pos
        return np.concatenate([obj - eef, self.receptacle_point() - eef]).astype(np.float32)

    def object_offsets(self) -> dict[str, np.ndarray]:
        """Every graspable's body origin minus the end effector (world frame, m), name -> (3,): evaluation only."""
        eef, poses = self.eef_pos, self.object_poses()
        return {n: (poses[n][0] - eef).astype(np.float32) for n in self.graspables}

    def object_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Privileged state: every movable object's world pose, name → (pos (3,), quat wxyz (4,))."""
        d, ids = self.mj_data, self._rs.obj_body_id
        return {n: (d.xpos[ids[n]].copy(), d.xquat[ids[n]].copy()) for n in self._rs.objects_dict}
