"""Export rollouts for sharing: per rollout a folder with steps.parquet, poses.parquet, manifest.json
(the exact spec, the results row, provenance) and the policy camera as policy_view.gif and .mp4; a
compare pair (DIR/compare.json) also as one side-by-side video, baseline left, steered right.

Frames: the dashboard passes the images it recorded live (one per action chunk). From a results dir
there are none, so they are rendered again: each step's recorded `qpos_*` (the full MuJoCo qpos) is
put back into a LIBERO sim of the same task and the policy camera renders it. Rendering needs no
model and reproduces the scene exactly (positions are all a render depends on).

Videos: MP4 through imageio's ffmpeg plugin (imageio-ffmpeg ships its own ffmpeg binary in the
wheel, so it works offline), H.264 yuv420p so browsers and players open it.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from core.experiments.compare import ROLLOUT_METRICS, jsonable, read_pairs
from core.experiments.store import ResultStore
from core.sim.libero import CONTROL_HZ

LABEL_PX = 16


def provenance_of(model=None, spec: str | None = None) -> dict:
    """core.experiments.provenance's asset hashes and versions, {} if that module is absent."""
    try:
        from core.experiments.provenance import provenance
    except ImportError:  # the hook: older checkouts have no provenance module
        return {}
    return provenance(model, spec or ()) if model is not None else {}


def write_videos(out: Path, stem: str, frames: list[np.ndarray], fps: float) -> list[str]:
    """`stem`.gif and `stem`.mp4 from uint8 HWC frames; returns the file names written."""
    import imageio.v2 as imageio

    frames = [np.ascontiguousarray(f, np.uint8) for f in frames]
    if not frames:
        return []
    imageio.mimsave(out / f"{stem}.gif", frames, duration=1000.0 / fps, loop=0)
    # Even sizes for yuv420p; macro_block_size=1 keeps the frame size as it is.
    h, w = (frames[0].shape[0] // 2) * 2, (frames[0].shape[1] // 2) * 2
    with imageio.get_writer(out / f"{stem}.mp4", fps=fps, codec="libx264", pixelformat="yuv420p",
                            macro_block_size=1, ffmpeg_log_level="error") as wr:
        for f in frames:
            wr.append_data(f[:h, :w])
    return [f"{stem}.gif", f"{stem}.mp4"]


def side_by_side(left: list[np.ndarray], right: list[np.ndarray], labels=("baseline", "steered")) -> list[np.ndarray]:
    """Frames of two videos next to each other with a label bar; the shorter holds its last frame."""
    from PIL import Image, ImageDraw

    n = max(len(left), len(right))
    out = []
    for k in range(n):
        a, b = left[min(k, len(left) - 1)], right[min(k, len(right) - 1)]
        h = max(a.shape[0], b.shape[0])
        row = np.zeros((h + LABEL_PX, a.shape[1] + b.shape[1], 3), np.uint8)
        row[LABEL_PX:LABEL_PX + a.shape[0], :a.shape[1]] = a
        row[LABEL_PX:LABEL_PX + b.shape[0], a.shape[1]:] = b
        img = Image.fromarray(row)
        draw = ImageDraw.Draw(img)
        for x, text in ((2, labels[0]), (a.shape[1] + 2, labels[1])):
            draw.text((x, 2), text, fill=(255, 255, 255))
        out.append(np.asarray(img))
    return out


def rollout_manifest(row: dict, frames_note: str, **extra) -> dict:
    """The one manifest schema of an exported rollout, for `vlalens export` and the dashboard's export:
    the results row's fields (store.ROW_COLUMNS, core.experiments.store.results_row) but its id and
    provenance columns, the compared metrics, how the frames were made, the provenance as one dict,
    then `extra` (the source dir; the dashboard's spec history)."""
    prov = _provenance_fields()
    return dict(**{k: v for k, v in row.items() if k != "rollout_id" and k not in prov},
                metrics=jsonable({k: row.get(k) for k in ROLLOUT_METRICS}), frames_note=frames_note,
                provenance={k: row[k] for k in prov if k in row}, **extra)


def export_rollout(out_root: str | Path, rollout_id: str, steps_df, poses_df, manifest: dict,
                   frames: list[np.ndarray] | None = None, fps: float = CONTROL_HZ) -> Path:
    """Write one rollout's folder under `out_root`; `manifest` must hold the exact spec. Returns it."""
    if "spec" not in manifest:
        raise ValueError("manifest must name the exact spec (key 'spec')")
    out = Path(out_root) / (rollout_id or time.strftime("rollout-%Y%m%d-%H%M%S"))
    out.mkdir(parents=True, exist_ok=True)
    files = ["steps.parquet"]
    steps_df.to_parquet(out / "steps.parquet", index=False)
    if poses_df is not None:
        poses_df.to_parquet(out / "poses.parquet", index=False)
        files.append("poses.parquet")
    files += write_videos(out, "policy_view", frames or [], fps)
    doc = dict(rollout_id=rollout_id, **manifest, files=files, video_fps=fps if frames else None)
    if "provenance" not in doc:
        doc["provenance"] = {}
    (out / "manifest.json").write_text(json.dumps(_clean(doc), indent=2))
    return out


def export_pair(out_root: str | Path, base_frames, steered_frames, manifest: dict, fps: float = CONTROL_HZ) -> Path:
    """One side-by-side video of a compare pair (baseline left, steered right) + its manifest."""
    out = Path(out_root) / f"compare-{manifest['baseline']}-{manifest['steered']}"
    out.mkdir(parents=True, exist_ok=True)
    files = write_videos(out, "side_by_side", side_by_side(base_frames, steered_frames), fps)
    (out / "manifest.json").write_text(json.dumps(_clean(dict(**manifest, files=files, video_fps=fps)), indent=2))
    return out


def _clean(x):
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, (str, bytes)):
        x = x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    try:
        import pandas as pd

        if x is pd.NA or x is pd.NaT:
            return None
    except ImportError:
        pass
    return x


def render_policy_view(sim, steps_df, init: int, seed: int = 0, stride: int = 1) -> list[np.ndarray]:
    """The policy camera at the initial state and after every `stride`-th step, from recorded qpos.
    `sim` must be the rollout's task; it is reset to `init` and left at the last rendered state."""
    import mujoco

    cols = sorted((c for c in steps_df.columns if c.startswith("qpos_")), key=lambda c: int(c[5:]))
    sim.reset(init=init, seed=seed)
    if len(cols) != sim.mj_model.nq:
        raise ValueError(f"the steps table has {len(cols)} qpos columns but the sim's model has nq={sim.mj_model.nq}: "
                         f"not this task's rollout")
    cam = f"observation.images.{sim.cameras[0]}"
    frames = [sim.frame(render=True)[cam]]
    qpos = steps_df[cols].to_numpy()
    for q in qpos[stride - 1::stride]:
        m, d = sim.mj_model, sim.mj_data
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        frames.append(sim.frame(render=True)[cam])
    return frames


def export_results(results_dir: str | Path, out: str | Path, rollout: str | None = None, sim=None,
                   stride: int = 2, image_size: int = 128) -> list[Path]:
    """Export the rollouts of a results dir (or just `rollout`, and its compare partner's pair video).
    `sim`: a LiberoSim to render with (built per task otherwise, in this thread)."""
    import pandas as pd

    if isinstance(stride, bool) or not isinstance(stride, int) or stride < 1:
        raise ValueError(f"stride={stride!r} is invalid: expected an int >= 1")
    store = ResultStore(results_dir)
    rows = store.rollouts()
    if rows is None or not Path(results_dir).is_dir():
        raise FileNotFoundError(f"{str(results_dir)!r} holds no results (no rollouts.parquet or parts/): "
                                f"expected a dir written by `vlalens sweep` or `vlalens compare --out`")
    rows = rows[rows["error"].isna()]
    if rollout is not None and rollout not in set(rows["rollout_id"]):
        ids = ", ".join(sorted(rows["rollout_id"])[:5])
        raise KeyError(f"rollout {rollout!r} is not in {results_dir} (it has {len(rows)}: {ids}, …)")
    pairs = [p for p in read_pairs(results_dir) if rollout is None or rollout in (p["baseline"], p["steered"])]
    want = {rollout} if rollout else set(rows["rollout_id"])
    want |= {p[k] for p in pairs for k in ("baseline", "steered")}
    steps = store.steps()
    own, sims, frames, written = [], {}, {}, []
    fps = CONTROL_HZ / stride
    try:
        for row in rows[rows["rollout_id"].isin(want)].to_dict("records"):
            rid = row["rollout_id"]
            sdf = steps[steps["rollout_id"] == rid].sort_values("step") if steps is not None else None
            if sdf is None or sdf.empty:
                continue
            key = (row["suite"], int(row["task"]))
            s = sim if sim is not None and (sim.suite, int(sim.task)) == key else sims.get(key)
            if s is None:
                from core.sim.libero import LiberoSim

                s = sims[key] = LiberoSim(*key, int(row["init"]), int(row["seed"]), image_size=image_size,
                                          cameras=("image",))
                own.append(s)
            frames[rid] = render_policy_view(s, sdf, int(row["init"]), int(row["seed"]), stride)
            poses_path = Path(results_dir) / "poses" / f"{rid}.parquet"
            poses = pd.read_parquet(poses_path) if poses_path.exists() else None
            manifest = rollout_manifest(row, f"policy camera re-rendered from recorded qpos: initial state, then "
                                             f"every {stride} step(s)", source=str(results_dir))
            written.append(export_rollout(out, rid, sdf, poses, manifest, frames[rid], fps))
        for p in pairs:
            if p["baseline"] in frames and p["steered"] in frames:
                written.append(export_pair(out, frames[p["baseline"]], frames[p["steered"]],
                                           dict(source=str(results_dir), **p), fps))
    finally:
        for s in own:
            s.close()
    return written


def _provenance_fields() -> tuple[str, ...]:
    try:
        from core.experiments.provenance import FIELDS
    except ImportError:
        return ()
    return tuple(FIELDS)
