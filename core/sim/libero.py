"""One LIBERO task as a simulator, built on LeRobot's own LIBERO integration.

`LiberoSim` wraps `lerobot.envs.libero.LiberoEnv` (the env `lerobot-eval` builds) and returns
observations exactly as LeRobot's eval loop hands them to a policy's preprocessor:
`preprocess_observation` → task string (what `add_envs_task` adds) → the LIBERO env processor from
`make_env_pre_post_processors` (images flipped 180°, 8-D state = eef pos + axis-angle + gripper qpos).

Cost: a LIBERO step is ~10–25 ms of physics, but robosuite renders both cameras on *every* step
(100–500 ms). We switch the camera observables off and render them (with robosuite's own camera
sensor, so the pixels are identical) only when `observation(render=True)` asks; a policy needs new
images only when it computes a new action chunk.

Thread affinity: the offscreen GL context works only in the thread that created it; a sim built
in one thread and rendered in another silently returns black images. Create, reset, render and close
a `LiberoSim` in one thread (we check, and we reject blank renders).

The scene's objects (which one the instruction names, which one is placed, where they are) are the
`SceneObjects` mixin in core/sim/scene_objects.py.
"""

from __future__ import annotations

import threading

import numpy as np
import torch

from core.sim.assets import prepare_libero
from core.sim.objects import OFFSETS_KEY
from core.sim.render_context import keep_render_contexts
from core.sim.scene_objects import SceneObjects

SUITES = ("libero_spatial", "libero_object", "libero_goal", "libero_10")
# LeRobot's camera names (keys `observation.images.<name>`) → robosuite observable names.
CAMERAS = {"image": "agentview_image", "image2": "robot0_eye_in_hand_image"}
ROBOSUITE_HORIZON = 1000  # robosuite raises past this many steps (LeRobot's settle steps count too)
SETTLE_STEPS = 10  # LeRobot's settle steps after setting the init state
MAX_STEPS = ROBOSUITE_HORIZON - SETTLE_STEPS  # 990: the most control steps one episode can run
CONTROL_HZ = 20  # LIBERO's control rate: a step is 1 / CONTROL_HZ s (a frame per step plays in real time)
def _check_int(name: str, value, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
        raise ValueError(f"{name}={value!r} is invalid: expected an int in [{lo}, {hi}]")
    return int(value)


def _batch(tree):
    if isinstance(tree, dict):
        return {k: _batch(v) for k, v in tree.items()}
    return np.asarray(tree)[None]


def suite_info(suite: str):
    """(LIBERO benchmark object, number of tasks) for a suite name; ValueError for unknown names."""
    if suite not in SUITES:
        raise ValueError(f"suite={suite!r} is invalid: expected one of {', '.join(SUITES)}")
    prepare_libero()
    from lerobot.envs.libero import _get_suite

    bench = _get_suite(suite)
    return bench, len(bench.tasks)


def _make_env_class():
    from lerobot.envs.libero import LiberoEnv

    keep_render_contexts()  # before the env's first hard reset (LeRobot resets it once on creation)

    class _CameraOnDemandLiberoEnv(LiberoEnv):
        """LeRobot's LiberoEnv, tolerating switched-off cameras: its reset() (seed, init state, settle
        steps, control mode) stays LeRobot's own, and missing images get a placeholder we replace."""

        def _format_raw_obs(self, raw_obs):
            blank = np.zeros((self.observation_height, self.observation_width, 3), np.uint8)
            missing = {cam: blank for cam in self.camera_name if cam not in raw_obs}
            return super()._format_raw_obs({**raw_obs, **missing})

    return _CameraOnDemandLiberoEnv


def policy_sim(info, suite: str = "libero_object", task: int = 0, init: int = 0, seed: int = 0,
               max_steps: int | None = None, image_size: int | None = None) -> "LiberoSim":
    """A LiberoSim that renders exactly what a policy reads (`info`: its ModelInfo): the LIBERO cameras
    among its image features, at the resolution it was trained on. Rendering 256 px for a 128 px policy
    is wasted work and, resized, not the images it learned from. `image_size` overrides the size."""
    cameras = tuple(c for c in (k.removeprefix("observation.images.") for k in info.cameras) if c in CAMERAS)
    return LiberoSim(suite, task, init, seed=seed, image_size=image_size or info.image_size,
                     cameras=cameras or ("image", "image2"), max_steps=max_steps)


class LiberoSim(SceneObjects):
    """One LIBERO task (suite, task index) at one of its init states, stepped with 7-D actions
    (OSC delta pos, delta axis-angle, gripper -1 open / +1 close)."""

    def __init__(
        self,
        suite: str = "libero_object",
        task: int = 0,
        init: int = 0,
        seed: int = 0,
        image_size: int = 256,
        cameras: tuple[str, ...] = ("image", "image2"),
        max_steps: int | None = None,
    ):
        bench, n_tasks = suite_info(suite)
        task = _check_int("task", task, 0, n_tasks - 1)
        self._thread = threading.get_ident()
        from lerobot.envs.configs import LiberoEnv as LiberoEnvConfig
        from lerobot.envs.factory import make_env_pre_post_processors
        from lerobot.envs.libero import TASK_SUITE_MAX_STEPS, get_task_init_states

        self.suite, self.task = suite, task
        self.n_inits = len(get_task_init_states(bench, task))
        self.init = _check_int("init", init, 0, self.n_inits - 1)
        self.seed = _check_int("seed", seed, 0, 2**32 - 1)
        image_size = _check_int("image_size", image_size, 32, 1024)
        cameras = tuple(cameras)
        if not cameras or any(c not in CAMERAS for c in cameras) or len(set(cameras)) != len(cameras):
            raise ValueError(f"cameras={cameras!r} is invalid: expected distinct names from {tuple(CAMERAS)}")
        self.cameras, self.image_size = cameras, image_size
        self.max_steps = _check_int("max_steps", TASK_SUITE_MAX_STEPS[suite] if max_steps is None else max_steps, 1,
                                    MAX_STEPS)

        self._env = _make_env_class()(
            task_suite=bench,
            task_id=task,
            task_suite_name=suite,
            camera_name=[CAMERAS[c] for c in cameras],
            obs_type="pixels_agent_pos",
            observation_width=image_size,
            observation_height=image_size,
            episode_index=self.init,
            num_steps_wait=SETTLE_STEPS,
        )
        for cam in CAMERAS.values():  # off for good; _render() samples them on demand
            self._rs.modify_observable(cam, "enabled", False)
        # LeRobot's env processor for LIBERO (policy_cfg only matters for XVLA).
        self._env_pre, _ = make_env_pre_post_processors(LiberoEnvConfig(task=suite), policy_cfg=None)
        self.render_count = 0  # camera renders so far (each renders all cameras)
        self._instruction = None  # None: the task's own (see instruct)
        self.named = self.objects_of_interest[0]
        self.reset()

    # -- stepping ---------------------------------------------------------------------------------

    @property
    def _rs(self):
        """The robosuite/LIBERO env underneath (LiberoEnv → OffScreenRenderEnv → robosuite env)."""
        return self._env._env.env

    def _check_thread(self):
        if threading.get_ident() != self._thread:
            raise RuntimeError(
                "LiberoSim used from a thread other than the one that created it: its GL context "
                "only renders in its own thread (black images otherwise)"
            )

    def reset(self, init: int | None = None, seed: int | None = None) -> None:
        """Back to an init state (default: the current one). Rebuilds the MuJoCo model and data
        (robosuite hard reset): re-fetch `mj_model`/`mj_data` afterwards."""
        self._check_thread()
        if init is not None:
            self.init = _check_int("init", init, 0, self.n_inits - 1)
        if seed is not None:
            self.seed = _check_int("seed", seed, 0, 2**32 - 1)
        self._env.init_state_id = self.init
        self._env.reset(seed=self.seed)
        self._raw = self._rs._get_observations()  # without images (cameras are off)
        self._images = None  # last rendered images, None until the first render after reset
        self.steps = 0
        self.success = False  # latched: True once the task was achieved in this episode
        self._body_names = None

    def step(self, action) -> None:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (7,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be a finite array of shape (7,), got shape {a.shape}: {a!r}")
        if self.steps >= self.max_steps:
            raise RuntimeError(f"episode is over: max_steps={self.max_steps} reached; call reset()")
        # The ControlEnv's step, not LiberoEnv.step: that one auto-resets on success.
        self._raw, _, _, _ = self._env._env.step(a)
        self.steps += 1
        self.success = self.success or self._achieved()

    @property
    def done(self) -> bool:
        return self.success or self.steps >= self.max_steps

    # -- observations -----------------------------------------------------------------------------

    def _render(self) -> dict[str, np.ndarray]:
        """Render the cameras with robosuite's own camera sensors (same pixels as with them on)."""
        self._check_thread()
        # robosuite renders in whichever GL context is current: another sim's (made later in this thread)
        # would draw this scene with that context's buffers.
        self._rs.sim._render_context_offscreen.gl_ctx.make_current()
        images = {}
        for cam in self.cameras:
            ob = self._rs._observables[CAMERAS[cam]]
            ob.set_enabled(True)
            ob.update(timestep=0.0, obs_cache={}, force=True)
            img = ob.obs  # read before switching off: set_enabled() clears the value
            ob.set_enabled(False)
            if img.min() == img.max():
                raise RuntimeError(f"camera {cam!r} rendered a blank image (GL context in another thread?)")
            images[CAMERAS[cam]] = img
        self.render_count += 1
        return images

    def raw_observation(self, render: bool = True) -> dict:
        """LeRobot's LiberoEnv observation (numpy: `pixels`, `robot_state`), before any processing."""
        if render or self._images is None:
            self._images = self._render()
        return self._env._format_raw_obs({**self._raw, **self._images})

    def observation(self, render: bool = True) -> dict:
        """The observation exactly as LeRobot's eval loop feeds a policy preprocessor:
        `observation.images.image`/`image2` (1,3,H,W) float32 in [0,1], flipped 180°;
        `observation.state` (1,8) float32; `task` [instruction]; plus the transition keys LeRobot's
        pipeline adds (`action`: None, `next.reward`, ...), as in lerobot-eval. With render=False the
        images are the last rendered ones (rendered anyway if none since reset)."""
        from lerobot.envs.utils import preprocess_observation

        # Batch of one, as a gym SyncVectorEnv (what lerobot-eval steps) stacks each array.
        obs = preprocess_observation(_batch(self.raw_observation(render)))
        obs["task"] = [self.instruction]  # what add_envs_task adds for a one-env vector env
        obs = self._env_pre(obs)
        # LeRobot's key for privileged environment state; read only by models that ask for it.
        obs["observation.environment_state"] = torch.from_numpy(self.environment_state())[None]
        obs[OFFSETS_KEY] = self.object_offsets()
        return obs

    def frame(self, render: bool = True) -> dict:
        """The same observation as numpy for recording a LeRobot dataset: images (H,W,3) uint8
        upright (as the policy sees them), state (8,) float32, task str."""
        obs = self.observation(render)
        out = {"observation.state": obs["observation.state"][0].numpy(), "task": obs["task"][0]}
        for cam in self.cameras:
            img = obs[f"observation.images.{cam}"][0].permute(1, 2, 0).numpy()
            out[f"observation.images.{cam}"] = np.round(img * 255).astype(np.uint8)
        return out

    # -- state ------------------------------------------------------------------------------------

    @property
    def instruction(self) -> str:
        """The instruction the episode is about: the task's own, or the one `instruct` set."""
        return self._instruction or self.task_instruction

    @property
    def task_instruction(self) -> str:
        """The task's own instruction, whatever `instruct` set."""
        return self._env.task_description

    @property
    def eef_pos(self) -> np.ndarray:
        return np.array(self._raw["robot0_eef_pos"])

    @property
    def eef_quat(self) -> np.ndarray:
        """End-effector orientation, quaternion xyzw (robosuite's convention)."""
        return np.array(self._raw["robot0_eef_quat"])

    @property
    def gripper_qpos(self) -> np.ndarray:
        return np.array(self._raw["robot0_gripper_qpos"])

    @property
    def gripper_opening(self) -> float:
        """0 closed .. 1 fully open, from the two finger joints and their ranges."""
        # Panda fingers: joint ranges [0, w] and [-w, 0], closed at 0: opening = |q1| + |q2| over 2w.
        gripper = self._rs.robots[0].gripper
        lo, hi = self.mj_model.jnt_range[[self.mj_model.joint(j).id for j in gripper.joints]].T
        width, span = np.abs(self.gripper_qpos).sum(), np.maximum(np.abs(lo), np.abs(hi)).sum()
        return float(np.clip(width / span, 0.0, 1.0))

    @property
    def qpos(self) -> np.ndarray:
        return self.mj_data.qpos.copy()

    @property
    def joint_pos(self) -> np.ndarray:
        """The 7 arm joint angles."""
        return np.array(self._raw["robot0_joint_pos"])

    @property
    def mj_model(self):
        """The raw `mujoco.MjModel` (new object after every reset)."""
        return self._rs.sim.model._model

    @property
    def mj_data(self):
        """The raw `mujoco.MjData` (new object after every reset)."""
        return self._rs.sim.data._data

    def body_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Every body's world pose: name → (pos (3,), quat wxyz (4,))."""
        import mujoco

        m, d = self.mj_model, self.mj_data
        if self._body_names is None:
            self._body_names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) or f"body{i}" for i in range(m.nbody)]
        return {n: (d.xpos[i].copy(), d.xquat[i].copy()) for i, n in enumerate(self._body_names)}

    def image_points(self, camera: str = "image") -> dict[str, np.ndarray]:
        """Where the policy's `camera` image shows each scene object's body origin (every graspable, the
        receptacle) and the gripper ('eef'): name -> (x, y) in [0, 1] of the image as the policy reads it
        (x right, y down; outside [0, 1] when out of view or behind the camera). Labels for training a
        vision tower. A pinhole projection with MuJoCo's camera pose and vertical field of view."""
        import mujoco

        m, d = self.mj_model, self.mj_data
        cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, CAMERAS[camera].removesuffix("_image"))
        points = {n: p for n, (p, _) in self.object_poses().items()}
        points["eef"] = self.eef_pos
        # Camera frame: x right, y up, looking along -z (MuJoCo's convention).
        rel = (np.array(list(points.values())) - d.cam_xpos[cam]) @ d.cam_xmat[cam].reshape(3, 3)
        depth = -rel[:, 2]
        f = 0.5 / np.tan(np.deg2rad(m.cam_fovy[cam]) / 2)  # focal length in image heights (square image)
        with np.errstate(divide="ignore", invalid="ignore"):
            x, y = 0.5 - f * rel[:, 0] / depth, 0.5 - f * rel[:, 1] / depth
        # The policy reads robosuite's upside-down render turned by 180 degrees (LeRobot's LIBERO
        # processor): the camera's view mirrored left-right.
        xy = np.where(depth[:, None] > 0, np.stack([x, y], axis=1), -1.0)
        return dict(zip(points, xy))

    def close(self) -> None:
        if self._env is not None:
            self._check_thread()
            self._env.close()
            self._env = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
