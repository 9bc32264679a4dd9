"""The scripted demonstrations, recorded for real: the recorder's checks, its LeRobotDataset and the
observations its frames give the policy. Training on them: test_embedded.py."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch


def test_record_rejects_bad_noise_and_inits(tmp_path):
    from core.cli.train import parse_inits
    from core.training.demos import record

    keep = tmp_path / "dataset"
    keep.mkdir()
    (keep / "marker").write_text("results")
    with pytest.raises(ValueError, match=r"noise=0.9 .*\[0, 0.5\]"):
        record(keep, "libero_object", 0, episodes=1, noise=0.9)
    with pytest.raises(ValueError, match=r"inits=range\(45, 60\) .*\[0, 49\]"):
        record(keep, "libero_object", 0, episodes=1, inits=range(45, 60))
    with pytest.raises(ValueError, match=r"objects: 'ketchup_1' is invalid: expected names from alphabet_soup_1, "):
        record(keep, "libero_object", 0, episodes=1, objects=["ketchup_1"])
    assert (keep / "marker").exists()  # a bad call leaves an existing dataset alone
    assert parse_inits("0:40") == range(0, 40) and parse_inits(None) is None
    for bad in ("5", "a:b", "7:3"):
        with pytest.raises(ValueError, match="--inits"):
            parse_inits(bad)


def test_a_repeated_image_is_linked_and_reads_back_as_lerobot_writes_it(tmp_path):
    """The recorder's dataset links a stale frame's PNG to the same camera's frame before instead of encoding
    it again; read back, every frame equals the same frames written by LeRobot's own dataset."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from core.training.demos import linking_dataset

    image = {"dtype": "image", "shape": (8, 8, 3), "names": ["height", "width", "channel"]}
    features = {"observation.images.image": image, "observation.images.image2": image,
                "action": {"dtype": "float32", "shape": (2,), "names": None}}
    a, b, c, d = np.random.default_rng(0).random((4, 8, 8, 3), dtype=np.float32)
    frames = [(a, c), (a, c), (a, d), (b, d), (b, d), (a, d)]  # (agent view, wrist)
    back = []
    for cls in (linking_dataset(), LeRobotDataset):
        root = tmp_path / cls.__name__
        ds = cls.create(repo_id="vlalens/linking", fps=20, root=root, features=features, use_videos=False)
        for i, (agent, wrist) in enumerate(frames):
            ds.add_frame({"observation.images.image": agent.copy(), "observation.images.image2": wrist.copy(),
                          "action": np.full(2, i, np.float32), "task": "t"})
        inodes = {k: [Path(f).stat().st_ino for f in ds.episode_buffer[k]] for k in features if "images" in k}
        ds.save_episode()
        ds.finalize()
        back.append(LeRobotDataset("vlalens/linking", root=root))
        if cls is not LeRobotDataset:
            x, y = inodes["observation.images.image"], inodes["observation.images.image2"]
            assert x[0] == x[1] == x[2] != x[3] == x[4] != x[5]
            assert y[0] == y[1] != y[2] == y[3] == y[4] == y[5] and not set(x) & set(y)
    assert len(back[0]) == len(back[1]) == len(frames)
    for i in range(len(frames)):
        for k in features:
            assert torch.equal(back[0][i][k], back[1][i][k])
    assert not torch.equal(back[0][2]["observation.images.image"], back[0][3]["observation.images.image"])


@pytest.mark.slow  # records a scripted demo (1-3 min): make test-all
def test_dataset_round_trips_through_lerobot(demo):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, ds, stats = demo
    assert stats["saved"] == 1 and stats["noisy"] in (0, 1)
    rec = json.loads((root / "vlalens_record.json").read_text())  # provenance train-embedded copies
    assert rec["inits"] == "3:4" and rec["noise"] == 0.2 and rec["environment_state"][0] == "object_minus_eef_xyz"
    back = LeRobotDataset("vlalens/libero_object_0", root=root)
    assert len(back) == ds.num_frames > 50
    item = back[0]
    assert item["observation.images.image"].shape == (3, 128, 128)
    assert item["observation.state"].shape == (14,) and item["action"].shape == (7,)
    assert "milk" in item["task"] and rec["objects"] == ["milk_1"] and rec["saved_per_object"] == {"milk_1": 1}
    assert rec["point_words"] == ["alphabet soup", "salad dressing", "cream cheese", "milk", "tomato sauce", "butter",
                                  "basket", "gripper"]
    points = torch.as_tensor(np.asarray(back.hf_dataset["label.points"]))
    assert points.shape == (len(back), 16) and points[0].min() >= 0 and points[0].max() <= 1
    assert torch.equal(points[1], points[0]) and not torch.equal(points[8], points[0])  # stale frames repeat
    fresh = np.asarray(back.hf_dataset["observation.camera_fresh"]).reshape(-1)
    assert fresh[0] and fresh[8] and not fresh[1]
    image = [back[i]["observation.images.image"] for i in (0, 7, 8)]
    assert torch.equal(image[1], image[0]) and not torch.equal(image[2], image[0])  # a stale frame repeats the image
    acts = torch.stack([back[i]["action"] for i in range(len(back))])
    assert (acts[:, 6] > 0).any() and (acts[:, 6] < 0).any()  # the gripper closes and opens


@pytest.mark.slow  # records a scripted demo (1-3 min): make test-all
def test_recorded_observations_feed_the_policy(demo, embedded_model):
    """Demonstration frames become policy observations (real images, manner-word instructions): what
    `vlalens sae train --dataset` collects residuals from."""
    from core.sae.collect import dataset_observations, policy_residuals

    root, ds, _ = demo
    obs = dataset_observations([root], every=8)
    assert len(obs) == len(range(0, ds.num_frames, 8))  # every 8th frame is a fresh render
    assert obs[0]["observation.environment_state"].shape == (6,)
    rows = policy_residuals(embedded_model, obs[:3], "vlm.L16.resid_post")
    assert rows.shape[1] == 576 and rows.shape[0] >= 3 * 20 and torch.isfinite(rows).all()

    # Prompt pairs on recorded scenes: both members share the frame, only the instruction differs.
    from core.sae.pairs import prompt_pair_latents, prompt_pairs
    from core.sae.saes import load_sae

    sae = load_sae(None, layer=16)
    pairs = prompt_pairs("open_close", n=2, bases=[o["task"] for o in obs[:2]])
    zp, zn = prompt_pair_latents(embedded_model, sae, pairs, "vlm.L16.resid_post", observations=obs[:2])
    assert zp.shape == zn.shape == (2, sae.cfg.d_sae) and not torch.equal(zp, zn)
