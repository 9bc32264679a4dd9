"""MuJoCo → viser bridge: one scene frame per body, its visual geoms as child meshes.

Meshes are sent once per model (decimated, core.sim.scene): plain-coloured geoms as simple meshes,
texture-coloured ones (LIBERO's objects, the tiled floor) as small glTF files with their vertex colours
or image. Each control step only the bodies that moved get a new position/wxyz, batched in
`server.atomic()` so a browser never draws half a step.
A "ghost" is a second, translucent copy of the robot's bodies posed from another rollout (compare).
Replay poses come from a Rollout's `poses` table (rollout_id, step, body, px..pz, qw..qz).
"""

from __future__ import annotations

import threading

import numpy as np

from core.sim.gltf import geom_glb
from core.sim.scene import DEFAULT_FACE_BUDGET, SceneMeshes, extract_scene

MOVE_EPS = 1e-5  # metres / quaternion units below which a body counts as still


def _rgb(rgba) -> tuple[int, int, int]:
    return tuple(int(round(255 * c)) for c in rgba[:3])


class SceneView:
    def __init__(self, server, root: str = "/sim", face_budget: int = DEFAULT_FACE_BUDGET):
        self.server, self.root, self.face_budget = server, root, face_budget
        self.scene: SceneMeshes | None = None
        self.frames: dict[str, object] = {}
        self.ghost: dict[str, object] = {}
        self._last: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._lock = threading.Lock()  # worker thread pushes poses, UI threads build/replay
        self.last_push_s = 0.0
        self._light()

    def _light(self) -> None:
        """Lights close to what the policy camera sees. LIBERO lights its scene dimly (a headlight of
        ambient 0.1 / diffuse 0.4 and two spot lights), and viser's default lights plus its environment
        map show the same textures far brighter (mean ≈ 222/255 against the policy image's ≈ 103).
        Chosen by rendering the agentview pose in headless Chromium: with these the mean is ≈ 120
        (tests/browser/test_scene_colour.py)."""
        sc = self.server.scene
        sc.add_light_ambient("/lights/ambient", intensity=1.0)
        sc.add_light_directional("/lights/sun", intensity=2.0)

        def dim(scene) -> None:
            # No environment map at all: measured, a lowered environment_intensity did not reach a tab
            # that connected later (floor ≈ 175/255), hdri=None did (≈ 126).
            scene.configure_environment_map(hdri=None)
            scene.configure_default_lights(enabled=False)

        dim(sc)
        self.server.on_client_connect(lambda client: dim(client.scene))

    # -- building ---------------------------------------------------------------------------------
    def load_model(self, mj_model, mj_data=None) -> SceneMeshes:
        """(Re)build the scene for a model; same model hash → meshes come from the disk cache."""
        scene = extract_scene(mj_model, self.face_budget)
        with self._lock, self.server.atomic():
            self.server.scene.remove_by_name(self.root)
            self.frames, self.ghost, self._last = {}, {}, {}
            for body in scene.bodies:
                self.frames[body] = self.server.scene.add_frame(f"{self.root}/{body}", show_axes=False)
            for k, g in enumerate(scene.geoms):
                name = f"{self.root}/{g.body}/g{k}"
                if g.colors is not None or g.texture is not None:
                    self.server.scene.add_glb(name, geom_glb(g), position=g.pos, wxyz=g.wxyz,
                                              cast_shadow=False, receive_shadow=False)
                    continue
                self.server.scene.add_mesh_simple(
                    name, g.vertices, g.faces, color=_rgb(g.rgba),
                    opacity=None if g.rgba[3] >= 0.999 else float(g.rgba[3]),
                    position=g.pos, wxyz=g.wxyz, side="double", cast_shadow=False, receive_shadow=False)
            self.scene = scene
        if mj_data is not None:
            self.push_data(mj_data)
        return scene

    def focus(self, mj_data) -> tuple[np.ndarray, np.ndarray]:
        """A camera (position, look_at) framing the moving bodies (robot and objects), not the room."""
        ids = [i for b, i in zip(self.scene.bodies, self.scene.body_ids) if b not in ("world", "floor")]
        pts = np.asarray(mj_data.xpos[ids]) if ids else np.zeros((1, 3))
        look = pts.mean(axis=0)
        span = max(0.6, float(np.ptp(pts, axis=0).max()))
        return look + np.array([1.1, -0.9, 0.8]) * span, look

    def add_ghost(self, prefix: str = "robot0_", opacity: float = 0.3, color=(80, 140, 255)) -> None:
        """A translucent copy of the bodies whose name starts with `prefix` (the arm; gripper too)."""
        if self.scene is None:
            return
        keep = {b for b in self.scene.bodies if b.startswith(prefix) or b.startswith("gripper0")}
        with self._lock, self.server.atomic():
            self.server.scene.remove_by_name(f"{self.root}_ghost")
            self.ghost = {b: self.server.scene.add_frame(f"{self.root}_ghost/{b}", show_axes=False) for b in keep}
            for k, g in enumerate(self.scene.geoms):
                if g.body in keep:
                    self.server.scene.add_mesh_simple(
                        f"{self.root}_ghost/{g.body}/g{k}", g.vertices, g.faces, color=color, opacity=opacity,
                        position=g.pos, wxyz=g.wxyz, cast_shadow=False, receive_shadow=False)

    def remove_ghost(self) -> None:
        with self._lock:
            self.server.scene.remove_by_name(f"{self.root}_ghost")
            self.ghost = {}

    # -- updating ---------------------------------------------------------------------------------
    def push_data(self, mj_data) -> int:
        if self.scene is None:
            return 0
        pos, quat = mj_data.xpos[self.scene.body_ids], mj_data.xquat[self.scene.body_ids]
        return self.push({b: (pos[i], quat[i]) for i, b in enumerate(self.scene.bodies)})

    def push(self, poses: dict, ghost: bool = False) -> int:
        """Send the poses (name → (pos, wxyz)) of bodies that moved; returns how many were sent."""
        import time

        t0 = time.perf_counter()
        frames = self.ghost if ghost else self.frames
        sent = 0
        with self._lock, self.server.atomic():
            for name, (p, q) in poses.items():
                h = frames.get(name)
                if h is None:
                    continue
                key = ("ghost", name) if ghost else name
                last = self._last.get(key)
                if last is not None and np.abs(last[0] - p).max() < MOVE_EPS and np.abs(last[1] - q).max() < MOVE_EPS:
                    continue
                h.position, h.wxyz = np.asarray(p, float), np.asarray(q, float)
                self._last[key] = (np.array(p, float), np.array(q, float))
                sent += 1
        self.last_push_s = time.perf_counter() - t0
        return sent


def poses_by_step(poses_df) -> dict[int, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """A Rollout's poses table → {step: {body: (pos, wxyz)}} for the replay scrubber."""
    out: dict[int, dict] = {}
    if poses_df is None or len(poses_df) == 0:
        return out
    arr_p = poses_df[["px", "py", "pz"]].to_numpy()
    arr_q = poses_df[["qw", "qx", "qy", "qz"]].to_numpy()
    for i, (step, body) in enumerate(zip(poses_df["step"].to_numpy(), poses_df["body"].to_numpy())):
        out.setdefault(int(step), {})[body] = (arr_p[i], arr_q[i])
    return out


class Replay:
    """A scrubber over a recorded rollout: `show(step)` poses the scene (or the ghost) at that step."""

    def __init__(self, view: SceneView, poses_df, ghost: bool = False):
        self.view, self.ghost = view, ghost
        self.steps = poses_by_step(poses_df)
        self.max_step = max(self.steps) if self.steps else -1

    def show(self, step: int) -> int:
        if not self.steps:
            return 0
        step = min(max(int(step), min(self.steps)), self.max_step)
        return self.view.push(self.steps[step], ghost=self.ghost)
