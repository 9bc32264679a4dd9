"""Export (core.experiments.export, `vlalens export`): parquet + manifest with the exact spec + GIF and
MP4 of the policy view, and a compare pair as one side-by-side video; real tiny model, real LIBERO."""

import json

import imageio.v2 as imageio
import numpy as np
import pandas as pd
import pytest

from core.experiments.compare import compare
from core.experiments.export import export_results, export_rollout
from core.experiments.store import ResultStore

STEPS = 4


@pytest.fixture(scope="module")
def results(tiny_model, tiny_sim, tmp_path_factory):
    """A compare pair in a results dir, plus the policy image the sim rendered live after step 1."""
    from core.experiments.rollout import run_rollout

    out = tmp_path_factory.mktemp("results")
    live = {}

    def run(spec, rid):
        def grab(rec, poses):
            if rec["step"] == 1 and spec != "none":
                live["after_step1"] = tiny_sim.frame(render=True)[f"observation.images.{tiny_sim.cameras[0]}"]
        return run_rollout(tiny_model, tiny_sim, spec, steps=STEPS, seed=2, init=1, rollout_id=rid, on_step=grab)

    c = compare(tiny_model, tiny_sim, "clamp:L1:3,L1:5@40", init=1, seed=2, steps=STEPS, out=out, run=run)
    return out, c, live


def test_export_writes_parquet_manifest_gif_mp4_and_one_pair_video(results, tiny_sim, tmp_path):
    src, c, live = results
    paths = export_results(src, tmp_path, sim=tiny_sim, stride=1)
    names = sorted(p.name for p in paths)
    assert names == sorted([c.ids[0], c.ids[1], f"compare-{c.ids[0]}-{c.ids[1]}"])
    steered = tmp_path / c.ids[1]
    man = json.loads((steered / "manifest.json").read_text())
    assert man["spec"] == "clamp:L1:3,L1:5@40" and man["condition"] == "steered" and man["init"] == 1
    assert set(man["files"]) == {"steps.parquet", "poses.parquet", "policy_view.gif", "policy_view.mp4"}
    assert man["provenance"]["policy_sha256"] and man["provenance"]["torch_version"]  # asset hash + versions
    stored = ResultStore(src).steps()
    pd.testing.assert_frame_equal(pd.read_parquet(steered / "steps.parquet").reset_index(drop=True),
                                  stored[stored["rollout_id"] == c.ids[1]].reset_index(drop=True))
    gif = imageio.mimread(steered / "policy_view.gif")
    mp4 = [f for f in imageio.get_reader(steered / "policy_view.mp4", format="FFMPEG")]
    assert len(gif) == len(mp4) == STEPS + 1  # the initial state, then every step
    size = tiny_sim.image_size
    assert mp4[0].shape == (size, size, 3)
    # Re-rendered from recorded qpos = what the camera showed live (frame 2 = after steps 0 and 1).
    assert np.abs(np.asarray(gif[2])[..., :3].astype(float) - live["after_step1"]).mean() < 2.0
    pair = tmp_path / f"compare-{c.ids[0]}-{c.ids[1]}"
    side = [f for f in imageio.get_reader(pair / "side_by_side.mp4", format="FFMPEG")]
    assert len(side) == STEPS + 1 and side[0].shape[1] == 2 * size  # baseline | steered, one video
    pm = json.loads((pair / "manifest.json").read_text())
    assert pm["baseline"] == c.ids[0] and pm["steered"] == c.ids[1] and pm["spec"] == "clamp:L1:3,L1:5@40"


def test_export_one_rollout_and_bad_input(results, tiny_sim, tmp_path, capsys):
    src, c, _ = results
    only = export_results(src, tmp_path, rollout=c.ids[0], sim=tiny_sim, stride=2)
    # One rollout asked for; it is half of a compare pair, so its partner and the pair video come too.
    assert sorted(p.name for p in only) == sorted([c.ids[0], c.ids[1], f"compare-{c.ids[0]}-{c.ids[1]}"])
    assert len(imageio.mimread(tmp_path / c.ids[0] / "policy_view.gif")) == 1 + STEPS // 2
    with pytest.raises(KeyError, match="rollout 'nope' is not in"):
        export_results(src, tmp_path, rollout="nope", sim=tiny_sim)
    with pytest.raises(ValueError, match="stride=0"):
        export_results(src, tmp_path, stride=0)
    from core.cli import main

    assert main(["export", str(tmp_path / "empty"), "--out", str(tmp_path / "x")]) == 2
    assert "holds no results" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()  # nothing written on bad input


def test_export_rollout_with_live_frames_as_the_dashboard_does(tmp_path):
    steps = pd.DataFrame({"rollout_id": ["r"] * 3, "step": [0, 1, 2]})
    frames = [np.full((32, 32, 3), v, np.uint8) for v in (0, 120, 250)]
    out = export_rollout(tmp_path, "r", steps, None, {"spec": "add:L1:3@2", "spec_history": []}, frames, fps=2.5)
    man = json.loads((out / "manifest.json").read_text())
    assert man["files"] == ["steps.parquet", "policy_view.gif", "policy_view.mp4"] and man["video_fps"] == 2.5
    mp4 = [f for f in imageio.get_reader(out / "policy_view.mp4", format="FFMPEG")]
    assert len(mp4) == 3 and abs(float(mp4[2].mean()) - 250) < 6  # H.264 is lossy, a flat frame nearly exact
    with pytest.raises(ValueError, match="exact spec"):
        export_rollout(tmp_path, "r2", steps, None, {}, frames)
