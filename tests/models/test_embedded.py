"""The embedded policy's training, for real on a small slice: a recorded or random LeRobotDataset -> cached VLM
prefixes -> expert training; and the shipped checkpoint's integrity. The recording itself: test_demos.py."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from core.models.embedded.build import ASSET_DIR


def _random_dataset(root: Path, tasks: list[str], cameras=("image",)):
    """A one-episode dataset of random frames in the recorder's layout, one frame per task string, read back
    as training reads it (the writer's own table is empty after finalize)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from core.training.demos import features

    ds = LeRobotDataset.create(repo_id="vlalens/random", fps=20, root=root, use_videos=False,
                               features=features(128, 8, 2, cameras=cameras))
    rng = np.random.default_rng(0)
    for task in tasks:
        ds.add_frame({**{f"observation.images.{c}": rng.random((128, 128, 3), dtype=np.float32) for c in cameras},
                      "observation.state": rng.standard_normal(8).astype(np.float32),
                      "action": rng.standard_normal(7).astype(np.float32), "observation.camera_fresh": np.array([True]),
                      "label.points": rng.random(4, dtype=np.float32), "task": task,
                      **({"label.wrist_points": rng.random(4, dtype=np.float32) - 0.5} if "image2" in cameras else {})})
    ds.save_episode()
    ds.finalize()
    return LeRobotDataset("vlalens/random", root=root)


def test_a_second_camera_is_a_second_image_in_the_prefix(tmp_path):
    """The wrist camera as a second input (`cameras`): its image through the same vision tower, its tokens
    after the agent view's, which it leaves as they were; the training cache holds both."""
    from lerobot.policies.factory import make_pre_post_processors

    from core.models.embedded.build import build_policy
    from core.training import cache as C
    from core.training import embedded as T

    policy = build_policy(state_dim=8, cameras=("image", "image2"))
    assert list(policy.config.image_features) == ["observation.images.image", "observation.images.image2"]
    g = torch.Generator().manual_seed(0)
    images, masks = policy.prepare_images({k: torch.rand(1, 3, 128, 128, generator=g)
                                           for k in policy.config.image_features})
    lang = torch.ones(1, 4, dtype=torch.long), torch.ones(1, 4, dtype=torch.bool)
    state = policy.prepare_state({"observation.state": torch.zeros(1, 8)})
    with torch.no_grad():
        both, _, _ = policy.model.embed_prefix(images, masks, *lang, state=state)
        one, _, _ = policy.model.embed_prefix(images[:1], masks[:1], *lang, state=state)
        n = policy.model.vlm_with_expert.embed_image(images[1]).shape[1]
    assert n > 0 and both.shape[1] == one.shape[1] + n
    torch.testing.assert_close(both[:, :n], one[:, :n])  # the agent view's tokens
    assert not torch.allclose(both[:, n:2 * n], both[:, :n])  # then the wrist's
    torch.testing.assert_close(both[:, 2 * n:], one[:, n:])  # then the text and the state, as before
    ds = _random_dataset(tmp_path / "ds", ["pick up the milk"] * 3, cameras=("image", "image2"))
    pre, _ = make_pre_post_processors(policy.config, dataset_stats=T.dataset_stats([ds]))
    cache = C.cache_prefixes(policy, pre, ds, [0, 1, 2])
    assert len(cache["masks"]) == 3 and cache["keys"][0].shape[1] == cache["masks"][0].shape[0] > 2 * n


def test_the_vision_phase_reads_each_cameras_frames_with_its_own_labels(tmp_path):
    """A dataset with the wrist camera gives the tower its wrist frames too, each with the wrist's labels
    (`label.wrist_points`), under the episode of its frame; an agent-view dataset only its own."""
    from core.training.embedded import vision_frames

    both = _random_dataset(tmp_path / "both", ["pick up the milk"] * 3, cameras=("image", "image2"))
    images, points, episode, camera = vision_frames([both])
    assert camera.tolist() == ["image"] * 3 + ["image2"] * 3 and episode.tolist() == [0] * 6
    wrist = np.asarray(both.hf_dataset["label.wrist_points"], dtype=np.float32).reshape(3, 2, 2)
    assert np.array_equal(points[3:], wrist) and (points[3:] < 0.5).all() and (points[:3] >= 0).all()
    assert torch.equal(images[4], both[1]["observation.images.image2"])
    one = _random_dataset(tmp_path / "one", ["pick up the milk"] * 2)
    images, points, episode, camera = vision_frames([both, one])
    assert camera.tolist() == ["image"] * 3 + ["image2"] * 3 + ["image"] * 2 and episode.tolist()[-2:] == [1, 1]


def test_cache_only_names_datasets_of_the_recipe(tmp_path):
    """Caching half a recipe takes datasets of its own list and no training steps; anything else is refused
    before any dataset is read."""
    from core.training.embedded import train_embedded

    a, b = tmp_path / "dataset0", tmp_path / "dataset1"
    for kw, bad in [(dict(steps=0, cache_only=[b]), "dataset1"), (dict(steps=10, cache_only=[a]), "dataset0")]:
        with pytest.raises(ValueError, match=f"cache_only=.*{bad}.* is invalid: expected steps 0 and datasets among"):
            train_embedded(tmp_path, tmp_path / "out", "libero_object", 0, 1, datasets=[a], **kw)


@pytest.mark.slow  # records a scripted demo (1-3 min): make test-all
def test_a_few_training_steps_reduce_the_loss(demo):
    from lerobot.policies.factory import make_pre_post_processors

    from core.training import cache as C
    from core.training import embedded as T
    from core.models.embedded.build import build_policy

    _, ds, _ = demo
    policy = build_policy(state_dim=14, train_state_proj=False)
    stats = T.dataset_stats([ds])
    pre, _ = make_pre_post_processors(policy.config, dataset_stats=stats)
    frames = list(range(0, 64, 4))
    rows_cache = C.cache_prefixes(policy, pre, ds, frames)
    assert len(rows_cache["keys"]) == 16 and rows_cache["keys"][0].shape[0] == 30  # one K per VLM layer
    k3, m3 = rows_cache["keys"][3], rows_cache["masks"][3]
    cache = C.pad_cache(rows_cache)
    assert cache["keys"].shape[:2] == (30, 16) and rows_cache["keys"][3] is None  # the lists are emptied
    assert torch.equal(cache["keys"][:, 3, : m3.shape[0]], k3) and torch.equal(cache["masks"][3, : m3.shape[0]], m3)
    targets, pad = C.chunk_targets(ds, policy.config.chunk_size)
    a = stats["action"]
    targets = C.pad_actions((targets - a["mean"]) / a["std"], policy.config.max_action_dim)[frames]
    before = {k: v.clone() for k, v in policy.state_dict().items() if "text_model" in k or "state_proj" in k}
    # The same fixed noise and times before and after: a deterministic measure of the loss.
    g = torch.Generator().manual_seed(1)
    rows = list(range(16))
    noise, t = torch.randn((16, *targets.shape[1:]), generator=g), torch.rand(16, generator=g) * 0.9 + 0.05
    with torch.no_grad():
        start = float(T.flow_matching_loss(policy, cache, targets, pad[frames], rows, noise, t))
        with T.fused_attention(policy):  # the training's fused attention is LeRobot's eager one, to rounding
            fused = float(T.flow_matching_loss(policy, cache, targets, pad[frames], rows, noise, t))
    assert abs(fused - start) < 1e-5 * start
    assert "eager_attention_forward" not in vars(policy.model.vlm_with_expert)  # restored after the block
    T.train_expert(policy, cache, targets, pad[frames], steps=60, batch=16, lr=1e-3)
    with torch.no_grad():
        end = float(T.flow_matching_loss(policy, cache, targets, pad[frames], rows, noise, t))
    assert end < 0.7 * start
    after = policy.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)  # VLM and state projection stay frozen


@pytest.mark.slow  # records a scripted demo (1-3 min): make test-all
def test_prefix_phase_saves_and_resumes(demo, tmp_path):
    """The cached prefixes are saved under a key of what they depend on and read back whole by a second run."""
    from lerobot.policies.factory import make_pre_post_processors

    from core.models.embedded.build import build_policy
    from core.training import cache as C
    from core.training import embedded as T

    _, ds, _ = demo
    policy = build_policy(state_dim=14, train_state_proj=False)
    stats = T.dataset_stats([ds])
    pre, _ = make_pre_post_processors(policy.config, dataset_stats=stats)
    key = {"datasets": "demo", "frame_stride": 16, "seed": 0, "state_dim": 14, "vision": "random, frozen"}
    first = C.prefix_phase(policy, pre, [ds], stats["action"], 16, tmp_path, key)
    assert len(list(tmp_path.glob("prefixes-*.pt"))) == 1
    again = C.prefix_phase(policy, pre, [ds], stats["action"], 16, tmp_path, key)
    assert all(torch.equal(first[0][0][k], again[0][0][k]) for k in ("keys", "values", "masks"))
    assert torch.equal(first[1], again[1]) and torch.equal(first[2], again[2]) and first[3] == again[3] == ds.num_frames
    # A dataset already cached is read back, not cached again, whatever else the run trains on.
    twice = C.prefix_phase(policy, pre, [ds, ds], stats["action"], 16, tmp_path, key)
    assert len(twice[0]) == 2 and len(list(tmp_path.glob("prefixes-*.pt"))) == 1 and len(twice[1]) == 2 * len(first[1])
    C.prefix_phase(policy, pre, [ds], stats["action"], 16, tmp_path, {**key, "seed": 1})  # another key: its own file
    assert len(list(tmp_path.glob("prefixes-*.pt"))) == 2


@pytest.mark.slow  # records a scripted demo (1-3 min): make test-all
def test_chunk_targets_pad_at_episode_end(demo):
    from core.training.cache import chunk_targets

    _, ds, _ = demo
    targets, pad = chunk_targets(ds, 16)
    n = ds.num_frames
    assert pad[0].all() and pad[n - 1].sum() == 1
    assert torch.equal(targets[n - 1, 5], targets[n - 1, 0])


shipped = pytest.mark.skipif(not (ASSET_DIR / "expert.safetensors").exists(), reason="no shipped checkpoint")


@shipped
def test_shipped_checkpoint_hash_and_load(embedded_model):
    from safetensors.torch import load_file

    meta = json.loads((ASSET_DIR / "meta.json").read_text())
    digest = hashlib.sha256((ASSET_DIR / "expert.safetensors").read_bytes()).hexdigest()
    assert digest == (ASSET_DIR / "expert.safetensors.sha256").read_text().split()[0]
    shipped_sd = load_file(str(ASSET_DIR / "expert.safetensors"))
    sd = embedded_model.policy.state_dict()
    for k in list(shipped_sd)[:50]:
        torch.testing.assert_close(sd[k], shipped_sd[k].float())
    assert embedded_model.info.state_dim == meta["state_dim"]


@shipped
def test_warm_start_loads_the_expert_and_refuses_another_recipe(tmp_path):
    """`train-embedded --init DIR` continues DIR's expert: the trainable expert is DIR's after warm_start, and a
    checkpoint of another seed, state or vision recipe (other inputs to the expert) is refused in one line."""
    from safetensors.torch import load_file

    from core.models.embedded.build import build_policy
    from core.training.embedded import trainable_parameters, warm_start

    meta = json.loads((ASSET_DIR / "meta.json").read_text())
    policy = build_policy(state_dim=meta["state_dim"], seed=meta["recipe"]["seed"], **meta.get("policy", {}))
    expect = {"seed": meta["recipe"]["seed"], "state_dim": meta["state_dim"], "vision": None}
    report = warm_start(policy, ASSET_DIR, expect)
    assert report["steps_before"] == meta["recipe"]["steps"] + ((meta.get("init") or {}).get("steps_before") or 0)
    shipped_sd = load_file(str(ASSET_DIR / "expert.safetensors"))
    train = {id(p) for p in trainable_parameters(policy)}
    loaded = {n: p for n, p in policy.named_parameters() if id(p) in train}
    assert loaded and all(torch.equal(p, shipped_sd[n].float()) for n, p in loaded.items())
    with pytest.raises(ValueError, match=r"trained with seed 0, this run has 7"):
        warm_start(policy, ASSET_DIR, {**expect, "seed": 7})
    with pytest.raises(ValueError, match=r"has no expert.safetensors"):
        warm_start(policy, tmp_path, expect)


def test_a_batch_gathers_rows_across_cache_parts():
    """Parts padded to their own lengths give the batch one padded cache of all their frames would give."""
    from core.training.cache import _collate, cache_rows, pad_cache

    g = torch.Generator().manual_seed(0)
    lengths = [5, 3, 7, 4, 6]
    frames = {"keys": [torch.randn(2, t, 1, 4, generator=g).half() for t in lengths],
              "masks": [torch.ones(t, dtype=torch.bool) for t in lengths]}
    frames["values"] = [k + 1 for k in frames["keys"]]
    whole = pad_cache({k: list(v) for k, v in frames.items()})
    parts = [pad_cache({k: v[:2] for k, v in frames.items()}), pad_cache({k: v[2:] for k, v in frames.items()})]
    assert parts[0]["masks"].shape[1] == 5 and parts[1]["masks"].shape[1] == 7 and cache_rows(parts) == 5
    # A frame shorter than the longest is zero past its end (its pads are masked, yet NaN times 0 is NaN).
    assert not whole["keys"][:, 1, 3:].any() and not whole["values"][:, 1, 3:].any()
    rows = [4, 0, 2, 2, 1]
    kv_whole, mask_whole = _collate(whole, rows)
    kv_parts, mask_parts = _collate(parts, rows)
    assert torch.equal(mask_parts, mask_whole)
    assert all(torch.equal(kv_parts[l][s], kv_whole[l][s]) for l in kv_whole for s in ("key_states", "value_states"))


@shipped
def test_a_warm_start_keeps_its_inits_normalisation():
    """`--init DIR` trains with DIR's own state and action statistics, read back exactly as exported."""
    from core.training.embedded import init_stats

    meta = json.loads((ASSET_DIR / "meta.json").read_text())
    stats = init_stats(ASSET_DIR)
    assert set(stats) == {"observation.state", "action"}
    assert stats["action"]["mean"].tolist() == meta["stats"]["action"]["mean"]
    assert stats["observation.state"]["std"].shape == (meta["state_dim"],)


@shipped
def test_a_train_embedded_out_dir_loads_as_a_model(tmp_path, embedded_model):
    """`vlalens train-embedded --out DIR` writes the embedded asset format; `--model DIR` loads it, assembled
    like the default (the same content hash gives the same assembled checkpoint)."""
    import shutil

    from core.hashes import policy_weights
    from core.models import checkpoint_kind, load_model
    from core.models.embedded.build import materialize

    out = tmp_path / "retrained"
    shutil.copytree(ASSET_DIR, out)
    assert checkpoint_kind(str(out)) == ("embedded", str(out))
    model = load_model(str(out), device="cpu")
    assert policy_weights(model) == materialize(verbose=False) / "model.safetensors"
    a, b = model.policy.state_dict(), embedded_model.policy.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in list(a)[:80])


def test_cache_builds_take_turns(tmp_path):
    """Two sweep workers materialising a fresh checkpoint at once must not build into each other's
    temporary dir (seen: one worker died with a safetensors I/O error)."""
    import threading
    import time

    from core.paths import exclusive

    order, a_in = [], threading.Event()

    def a():
        with exclusive(tmp_path / "x.lock"):
            a_in.set()
            time.sleep(0.3)
            order.append("a_out")

    def b():
        a_in.wait()
        with exclusive(tmp_path / "x.lock"):
            order.append("b_in")

    threads = [threading.Thread(target=f) for f in (a, b)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert order == ["a_out", "b_in"]


def test_the_state_token_computed_anew_equals_the_prefix_pass_and_trains_the_state_projection(tmp_path):
    """`--state-proj trained`: the training recomputes each cached frame's state token through the frozen VLM
    from the frame's state; it must equal what the full prefix pass cached (float rounding: cached fp16),
    leave every other token's K/V alone, and carry the gradient to the state projection only."""
    from lerobot.policies.factory import make_pre_post_processors

    from core.models.embedded.build import build_policy
    from core.models.hooks import last_token_index
    from core.training import cache as C
    from core.training import embedded as T

    policy = build_policy(state_dim=8, train_state_proj=True)
    ds = _random_dataset(tmp_path / "ds", ["pick up the milk", "pick up the alphabet soup quickly"] * 2)
    stats = T.dataset_stats([ds])
    pre, _ = make_pre_post_processors(policy.config, dataset_stats=stats)
    cache = C.pad_cache(C.cache_prefixes(policy, pre, ds, [0, 1, 2, 3]))
    states = C.frame_states([ds], stats["observation.state"], 1, policy.config.max_state_dim)
    kv, mask = C._collate(cache, [0, 1, 2, 3])
    slot = last_token_index(mask)
    assert len(set(mask.sum(1).tolist())) == 2  # texts of two lengths: the state token's position differs
    with torch.no_grad():
        blanked = {l: {k: v.clone() for k, v in d.items()} for l, d in kv.items()}
        for d in blanked.values():
            for v in d.values():
                v[torch.arange(4), slot] = 0.0
        anew = C.with_state_token(policy, blanked, mask, states)
    for l in (0, 15, 29):
        for name in ("key_states", "value_states"):
            torch.testing.assert_close(anew[l][name], kv[l][name], atol=2e-2, rtol=2e-3)  # cached in fp16
            other = torch.ones_like(mask)
            other[torch.arange(4), slot] = False
            assert torch.equal(anew[l][name][other], blanked[l][name][other])
    params = T.trainable_parameters(policy)
    assert any(p is policy.model.state_proj.weight for p in params)
    frozen = {k: v.clone() for k, v in policy.state_dict().items() if "text_model" in k}
    before = policy.model.state_proj.weight.detach().clone()
    targets = torch.zeros(4, policy.config.chunk_size, policy.config.max_action_dim)
    pad = torch.ones(4, policy.config.chunk_size, dtype=torch.bool)
    T.train_expert(policy, cache, targets, pad, steps=2, batch=4, states=states)
    assert not torch.equal(policy.model.state_proj.weight, before)
    assert all(torch.equal(v, policy.state_dict()[k]) for k, v in frozen.items())
