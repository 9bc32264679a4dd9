"""The 3D view looks like the task: rendered by the browser from the policy camera's own pose, its
colours match what the policy camera sees (LIBERO's textures on the decimated meshes, floor included)."""

import threading
import time
from pathlib import Path

import numpy as np

ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts"
CELLS = 8  # compare 8x8 cells of mean colour: coarse enough to forgive decimation and lighting


def _in_worker(dashboard, fn, timeout=120):
    """fn(sim) in the rollout worker's thread (the sim's GL context renders only there)."""
    box, done = {}, threading.Event()
    dashboard.worker.call(lambda w: fn(w.sim), done=lambda r, e: (box.update(r=r, e=e), done.set()))
    assert done.wait(timeout), "worker did not answer"
    assert box["e"] is None, box["e"]
    return box["r"]


def _agentview(sim):
    """(position, wxyz in viser's OpenCV convention, vertical fov rad, upright policy image)."""
    import mujoco

    m, d = sim.mj_model, sim.mj_data
    cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "agentview")
    rot = d.cam_xmat[cam].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])  # MuJoCo looks down -z, y up
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, rot.ravel())
    # LeRobot turns robosuite's (upside-down) render by 180°, so the policy image is the camera's view
    # mirrored left-right; mirror it back to compare with a render from the camera's true pose.
    image = np.fliplr(sim.frame()["observation.images.image"])
    return d.cam_xpos[cam].copy(), q, np.deg2rad(float(m.cam_fovy[cam])), image


def _cells(img: np.ndarray) -> np.ndarray:
    from PIL import Image

    small = Image.fromarray(np.ascontiguousarray(img[..., :3])).resize((CELLS, CELLS), Image.BOX)
    return np.asarray(small, float).reshape(-1, 3)


def _hue_hist(img: np.ndarray) -> np.ndarray:
    """Hue histogram (12 bins) of the pixels that have a colour at all (saturation > 0.15)."""
    from PIL import Image

    hsv = np.asarray(Image.fromarray(np.ascontiguousarray(img[..., :3])).convert("HSV"), float).reshape(-1, 3)
    h = hsv[hsv[:, 1] > 0.15 * 255, 0]
    hist = np.histogram(h, bins=12, range=(0, 256))[0].astype(float)
    return hist / max(hist.sum(), 1)


def test_3d_view_matches_the_policy_camera(page, dashboard):
    from PIL import Image

    dashboard.reset()  # sim at its init state and those poses in the scene, whatever ran before
    pos, wxyz, fov, policy = _in_worker(dashboard, _agentview)
    client = next(iter(dashboard.server.get_clients().values()))
    time.sleep(8)  # GLB meshes decode asynchronously; SwiftShader needs seconds for the first frames
    view = client.get_render(256, 256, wxyz=wxyz, position=pos, fov=fov, transport_format="png", timeout=180)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    Image.fromarray(view[..., :3]).save(ARTIFACTS / "scene_colour_view.png")
    Image.fromarray(policy).resize((256, 256)).save(ARTIFACTS / "scene_colour_policy.png")

    both = np.concatenate([view[..., :3], np.asarray(Image.fromarray(policy).resize((256, 256)))], axis=1)
    Image.fromarray(both).save(ARTIFACTS / "scene_colour_side_by_side.png")  # for a person to look at
    a, b = _cells(view), _cells(policy)
    print("cells: view mean", a.mean(0).round(1), "policy mean", b.mean(0).round(1),
          "median diff", np.median(np.abs(a - b).mean(axis=1)).round(1))
    lum_a = a.mean(axis=1)
    # Not uniformly dark (the bug: every object black): the view is bright and has contrast.
    assert lum_a.mean() > 60 and lum_a.std() > 8, (lum_a.mean(), lum_a.std())
    # Colours roughly match cell by cell. Tolerance: the two renderers light the scene differently
    # (MuJoCo's headlight and scene lights vs viser's default lights), decimation moves edges by a
    # few pixels, and the policy image is 128 px: measured here the median cell differs by ~20-35 of
    # 255 per channel, while the black-object scene differed by > 60 in the object cells and a
    # uniform grey floor by > 45. Median over cells, so the few cells on object edges do not decide.
    diff = np.abs(a - b).mean(axis=1)
    assert np.median(diff) < 45, f"median cell colour difference {np.median(diff):.1f} / 255"
    # Same overall tint (brown wood floor, not grey): mean colours' chromaticity within 0.06.
    chroma = lambda c: c.mean(axis=0) / max(c.mean(axis=0).sum(), 1e-6)  # noqa: E731
    assert np.abs(chroma(a) - chroma(b)).max() < 0.06, (chroma(a), chroma(b))
    # Coloured pixels fall in the same hues (the objects' labels): histogram intersection > 0.5.
    assert np.minimum(_hue_hist(view), _hue_hist(policy)).sum() > 0.5
