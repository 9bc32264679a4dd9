"""Scripted LIBERO demonstrations with manner words, recorded as a LeRobotDataset.

The instruction names the object to fetch (any graspable of the scene, not only the task's own) and wraps
it with a speed word and a height phrase that change the demonstration, so a policy trained on it must read
language: "quickly pick up the milk and place it in the basket, lifting it high". Every frame also carries
where the policy's camera shows each object and the gripper (`label.points`; the wrist camera's view of them,
when it is recorded, `label.wrist_points`): the vision tower's labels.
"""

from __future__ import annotations

import functools
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

# word -> ScriptedExpert parameter; "" is the plain instruction.
SPEEDS = {"": 1.0, "quickly ": 1.6, "slowly ": 0.5}
# Carry heights above the grasp (m). Lower than 0.15 the object catches the basket rim (measured).
HEIGHTS = {"": 0.22, ", lifting it high": 0.32, ", keeping it low": 0.15}
FPS = 20  # LIBERO's control rate
# Each camera's point labels: dataset key -> LeRobot's LIBERO camera key.
LABELS = {"label.points": "image", "label.wrist_points": "image2"}


@dataclass(frozen=True)
class Manner:
    speed_word: str = ""
    height_phrase: str = ""

    def instruction(self, base: str) -> str:
        return f"{self.speed_word}{base}{self.height_phrase}"

    @property
    def params(self) -> dict:
        return {"speed": SPEEDS[self.speed_word], "lift_height": HEIGHTS[self.height_phrase]}


ALL_MANNERS = [Manner(s, h) for s in SPEEDS for h in HEIGHTS]


def features(image_size: int, state_dim: int, n_points: int, cameras=("image",)) -> dict:
    image = {"dtype": "image", "shape": (image_size, image_size, 3), "names": ["height", "width", "channel"]}
    return {
        **{f"observation.images.{c}": image for c in cameras},
        "observation.state": {"dtype": "float32", "shape": (state_dim,), "names": None},
        "action": {"dtype": "float32", "shape": (7,), "names": None},
        # No "image" in this name: LeRobot validates any feature whose key contains "image" as a picture.
        "observation.camera_fresh": {"dtype": "bool", "shape": (1,), "names": None},
        # Not inputs: where each recorded camera (LABELS) shows each point class (record()'s `classes`), x, y in
        # [0, 1] (outside: out of its view).
        **{key: {"dtype": "float32", "shape": (2 * n_points,), "names": None}
           for key, cam in LABELS.items() if cam in cameras},
    }


@functools.cache
def linking_dataset():
    """LeRobotDataset, writing each distinct image once: a stale frame (the camera not rendered that step, 7 in
    8 frames) hard-links the PNG of the same camera's frame before instead of encoding the same pixels again
    (PNG at level 6 was a tenth of a recording's time). The files, and so the dataset, are the same bytes."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    class LinkingDataset(LeRobotDataset):
        def _save_image(self, image, fpath: Path, compress_level: int = 1) -> None:
            fpath = Path(fpath)
            camera = fpath.parent.parent  # images/<camera key>/episode-…/frame-….png
            last = vars(self).setdefault("_last", {}).get(camera)
            if (isinstance(image, np.ndarray) and last is not None and last[1].exists()
                    and last[0].shape == image.shape and np.array_equal(last[0], image)):
                os.link(last[1], fpath)  # the file it links stays the camera's last: same pixels, no copy
                return
            super()._save_image(image, fpath, compress_level)
            self._last[camera] = (np.array(image), fpath)

    return LinkingDataset


def point_classes(sim) -> tuple[list[str], list[str]]:
    """(scene names, words) of what `label.points` locates: every graspable, the receptacle, the gripper."""
    from core.sim.objects import object_word

    names = [*sim.graspables, sim.objects_of_interest[1], "eef"]
    return names, [*(object_word(n) for n in names[:-1]), "gripper"]


def record(root: Path, suite: str, task: int, episodes: int, seed: int = 0, image_stride: int = 8,
           image_size: int = 128, max_steps: int = 500, inits: range | None = None, noise: float = 0.0,
           objects: list[str] | None = None, environment_state: bool = False, cameras=("image",), progress=None):
    """Record `episodes` successful scripted episodes: attempt i fetches `objects[i % len(objects)]` (scene
    names, e.g. 'milk_1'; ['all']: every graspable; default the task's own object) from init state `inits[i // len(objects)]` (cycled;
    default all); manners and noise are drawn with `seed`. `observation.state` is LIBERO's 8-D robot state,
    plus the privileged object and receptacle offsets when `environment_state` (the older recipe). `cameras`:
    LeRobot's LIBERO camera keys recorded ("image" the agent view, which `label.points` refers to, "image2"
    the wrist, with `label.wrist_points`).

    Camera images are rendered every `image_stride` steps (renders cost 10x a physics step); frames in
    between repeat the last image and carry observation.camera_fresh = False.

    `noise` > 0 is DART-style noise injection: in half of the episodes (drawn) the executed translation
    is the expert's plus a slowly varying (AR(1), 0.9) Gaussian perturbation of std `noise` (action
    units, 1 = 5 cm), while the recorded action stays the expert's own. The expert corrects from
    wherever the noise took it, so the data shows how to recover from the policy's own drift.
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from core.sim.libero import LiberoSim
    from core.sim.objects import object_word, pick_and_place
    from core.sim.scripted import ScriptedExpert

    if not 0.0 <= noise <= 0.5:
        raise ValueError(f"noise={noise!r} is invalid: expected a std in [0, 0.5] action units")
    cameras = tuple(cameras)
    if "image" not in cameras or not set(cameras) <= {"image", "image2"} or len(set(cameras)) != len(cameras):
        raise ValueError(f"cameras={list(cameras)!r} is invalid: expected ['image'] or ['image', 'image2'] "
                         "(the agent view, then the wrist)")
    sim = LiberoSim(suite, task, init=0, seed=seed, image_size=image_size, cameras=cameras, max_steps=max_steps)
    if inits is None:
        inits = range(sim.n_inits)
    if len(inits) == 0 or min(inits) < 0 or max(inits) >= sim.n_inits:
        sim.close()
        raise ValueError(f"inits={inits!r} is invalid: expected a non-empty range within [0, {sim.n_inits - 1}]")
    objects = list(sim.graspables if objects == ["all"] else objects or sim.objects_of_interest[:1])
    bad, scene = [o for o in objects if o not in sim.graspables], sim.graspables
    if bad:
        sim.close()
        raise ValueError(f"objects: {bad[0]!r} is invalid: expected names from {', '.join(scene)}")
    names, words = point_classes(sim)
    root = Path(root)
    if root.exists():
        shutil.rmtree(root)
    state_dim = 8 + (len(sim.environment_state()) if environment_state else 0)
    ds = linking_dataset().create(repo_id=f"vlalens/{suite}_{task}", fps=FPS, root=root,
                               features=features(image_size, state_dim, len(names), cameras), use_videos=False)
    rng = np.random.default_rng(seed)
    stats = {"attempts": 0, "saved": 0, "noisy": 0, "saved_per_object": dict.fromkeys(objects, 0),
             "attempts_per_object": dict.fromkeys(objects, 0)}
    while stats["saved"] < episodes:
        if stats["attempts"] > 2 * episodes + 10:
            raise RuntimeError(f"scripted expert failed too often: {stats['saved']} of {stats['attempts']} episodes")
        manner = ALL_MANNERS[rng.integers(len(ALL_MANNERS))]
        i = stats["attempts"]
        obj = objects[i % len(objects)]
        text = manner.instruction(pick_and_place(object_word(obj)))
        sim.instruct(text)
        sim.reset(init=inits[(i // len(objects)) % len(inits)])
        sigma = noise if rng.random() < 0.5 else 0.0
        drift = np.zeros(3)
        expert = ScriptedExpert(sim, obj=obj, **manner.params)
        stats["attempts"] += 1
        stats["attempts_per_object"][obj] += 1
        step, idle = 0, 0
        # After the release the object still has to settle in the receptacle: keep recording a
        # few "stay put, open" steps (what the policy should do then, too).
        while not sim.done and idle < 20:
            idle += expert.done
            fresh = step % image_stride == 0
            obs = sim.observation(render=fresh)
            images = {k: obs[k][0].permute(1, 2, 0).numpy() for k in (f"observation.images.{c}" for c in cameras)}
            state = obs["observation.state"][0]
            if environment_state:
                state = torch.cat([state, obs["observation.environment_state"][0]])
            if fresh:  # the points of the images the frame shows (stale frames repeat the last render)
                labels = {key: np.concatenate([at[n] for n in names]).astype(np.float32)
                          for key, cam in LABELS.items() if cam in cameras for at in [sim.image_points(cam)]}
            action = expert.act().astype(np.float32)
            ds.add_frame({**images, "observation.state": state.numpy(), "action": action,
                          "observation.camera_fresh": np.array([fresh]), **labels, "task": text})
            drift = 0.9 * drift + np.sqrt(1 - 0.9**2) * sigma * rng.standard_normal(3)
            executed = action.copy()
            if not expert.done:  # let the object settle in peace
                executed[:3] += drift
            sim.step(executed)
            step += 1
        if sim.success:
            ds.save_episode()
            stats["saved"] += 1
            stats["noisy"] += sigma > 0
            stats["saved_per_object"][obj] += 1
            if progress:
                progress(stats)
        else:
            ds.clear_episode_buffer()
    ds.finalize()
    sim.close()
    # Provenance beside LeRobot's own metadata: what train-embedded copies into the checkpoint's meta.
    (root / "vlalens_record.json").write_text(json.dumps(
        {"suite": suite, "task": task, "episodes": episodes, "seed": seed, "image_stride": image_stride,
         "image_size": image_size, "cameras": list(cameras), "inits": f"{inits.start}:{inits.stop}",
         "noise": noise, "objects": objects, "points": names, "point_words": words,
         "environment_state": list(LiberoSim.ENVIRONMENT_STATE) if environment_state else [], **stats}, indent=1))
    # Reopen from disk: the writer object's in-memory table is empty after finalize().
    return LeRobotDataset(ds.repo_id, root=root), stats
