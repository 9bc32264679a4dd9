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


def _hue_hist(img: np.ndarray) -> tuple[np.ndarray, float]:
    """(hue histogram (12 bins), fraction of pixels) of the clearly coloured pixels: saturation > 0.25
    and value > 40/255. On this scene those are the objects' labels, ~2 % of the image; the floor's
    faint brown stays below (MuJoCo lights it a little more saturated than the browser does)."""
    from PIL import Image

    hsv = np.asarray(Image.fromarray(np.ascontiguousarray(img[..., :3])).convert("HSV"), float).reshape(-1, 3)
    sel = (hsv[:, 1] > 0.25 * 255) & (hsv[:, 2] > 40)
    hist = np.histogram(hsv[sel, 0], bins=12, range=(0, 256))[0].astype(float)
    return hist / max(hist.sum(), 1), float(sel.mean())


def test_3d_view_matches_the_policy_camera(page, dashboard):

    # The what-if paths are the dashboard's own drawing, not part of the task: off for this picture.
    enabled, dashboard.whatif_enabled = dashboard.whatif_enabled, False
    try:
        dashboard.reset()  # sim at its init state and those poses in the scene, whatever ran before
        pos, wxyz, fov, policy = _in_worker(dashboard, _agentview)
        dashboard.whatif.clear()
        _check(dashboard, pos, wxyz, fov, policy)
    finally:
        dashboard.whatif_enabled = enabled


def _check(dashboard, pos, wxyz, fov, policy):
    from PIL import Image

    client = next(iter(dashboard.server.get_clients().values()))
    time.sleep(8)  # GLB meshes decode asynchronously; SwiftShader needs seconds for the first frames
    view = client.get_render(256, 256, wxyz=wxyz, position=pos, fov=fov, transport_format="png", timeout=180)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    Image.fromarray(view[..., :3]).save(ARTIFACTS / "scene_colour_view.png")
    Image.fromarray(policy).resize((256, 256)).save(ARTIFACTS / "scene_colour_policy.png")

    both = np.concatenate([view[..., :3], np.asarray(Image.fromarray(policy).resize((256, 256)))], axis=1)
    Image.fromarray(both).save(ARTIFACTS / "scene_colour_side_by_side.png")  # for a person to look at
    a, b = _cells(view), _cells(policy)
    lum_a, lum_b = a.mean(axis=1), b.mean(axis=1)
    print("cells: view mean", a.mean(0).round(1), "policy mean", b.mean(0).round(1))
    # Not uniformly dark (the bug: every object black): the view is lit and has contrast.
    assert lum_a.mean() > 60 and lum_a.std() > 8, (lum_a.mean(), lum_a.std())
    # Overall brightness: the two renderers light the scene differently (MuJoCo: a dim headlight and
    # two spot lights; the browser: viser's lights, which we dim), so allow a factor of 2 either way.
    ratio = lum_a.mean() / lum_b.mean()
    assert 0.5 < ratio < 2.0, f"view/policy brightness ratio {ratio:.2f}"
    # Colour cell by cell, brightness divided out: chromaticity r/(r+g+b), g/(r+g+b) per 32×32 px
    # cell, the largest of the two differences. Measured on this scene: 0.015 median (0.010–0.019
    # under other lights we tried); a uniform grey image scores 0.033 (it misses the floor's brown
    # cast). Median over cells: the few on object edges (decimation moves them) do not decide.
    chroma = lambda c: c[:, :2] / np.maximum(c.sum(axis=1, keepdims=True), 1e-6)  # noqa: E731
    cell_diff = np.abs(chroma(a) - chroma(b)).max(axis=1)
    print("chroma: median cell diff", np.median(cell_diff).round(4), "mean", cell_diff.mean().round(4),
          "brightness ratio", round(ratio, 2))
    assert np.median(cell_diff) < 0.025, f"median cell chromaticity difference {np.median(cell_diff):.3f}"
    # Where it is bright and dark (floor planks, objects, the white robot) agrees: correlation of the
    # cells' brightness, measured 0.37–0.47 (the lights differ, so not close to 1).
    corr = np.corrcoef(lum_a, lum_b)[0, 1]
    assert corr > 0.2, f"cell brightness correlation {corr:.2f}"
    # The objects' colours: as many clearly coloured pixels as in the policy image (measured 2.0 % vs
    # 2.1 %; black objects, the bug, give none), in the same hues (histogram intersection,
    # 1 = identical: measured 0.80–0.84 under three light settings from mean 126 to 195 / 255).
    (h_view, f_view), (h_pol, f_pol) = _hue_hist(view), _hue_hist(policy)
    inter = float(np.minimum(h_view, h_pol).sum())
    print("coloured pixels", round(f_view, 4), round(f_pol, 4), "hue intersection", round(inter, 3),
          "brightness corr", round(float(corr), 3))
    assert f_view > 0.5 * f_pol, f"coloured pixels: {f_view:.3%} in the view, {f_pol:.3%} in the policy image"
    assert inter > 0.6, f"hue histogram intersection {inter:.2f}"
