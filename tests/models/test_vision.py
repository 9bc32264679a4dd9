"""The vision tower's training phase on real rendered LIBERO frames and the real SmolVLA-135: its labels
(token cells from the connector's own pixel shuffle, points to per-token targets) and a short run that
lowers the loss while touching nothing but the tower."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from core.training import vision as V

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def frames(libero_assets):
    from core.sim.libero import LiberoSim
    from core.training.demos import point_classes

    sim = LiberoSim("libero_object", task=0, init=0, seed=0, image_size=128, cameras=("image",))
    try:
        names, words = point_classes(sim)
        images, points = [], []
        for init in range(6):
            sim.reset(init=init)
            images.append(sim.observation(render=True)["observation.images.image"][0])
            at = sim.image_points("image")
            points.append(np.stack([at[n] for n in names]))
        return torch.stack(images), np.stack(points).astype(np.float32), words
    finally:
        sim.close()


@pytest.fixture(scope="module")
def policy():
    from core.models.embedded.build import build_policy

    return build_policy(state_dim=8, seed=0, train_state_proj=False)


def test_token_cells_and_point_targets(policy):
    cells = V.token_cells(policy)
    assert sorted(cells.tolist()) == list(range(16))  # every token one cell of the 4 x 4 grid
    pts = np.array([[[0.1, 0.9], [0.6, 0.3], [1.2, 0.5]]], dtype=np.float32)  # the last one out of view
    inside, offsets, visible = V.point_targets(pts, cells)
    assert visible.tolist() == [[True, True, False]]
    tok = {c: j for j, c in enumerate(cells.tolist())}
    assert inside[0, :, 0].nonzero().flatten().tolist() == [tok[3 * 4 + 0]]  # row 3 (y 0.9), column 0 (x 0.1)
    assert inside[0, :, 1].nonzero().flatten().tolist() == [tok[1 * 4 + 2]]
    assert inside[0, :, 2].sum() == 0 and inside.sum() == 2
    assert offsets[0, 0, 0].tolist() == pytest.approx([0.4, 0.6])


def test_a_short_run_lowers_the_loss_and_trains_only_the_tower(policy, frames):
    from transformers import AutoTokenizer

    images, points, words = frames
    assert words[-2:] == ["basket", "gripper"] and "milk" in words
    tok = AutoTokenizer.from_pretrained(policy.config.vlm_model_name)
    recipe = V.VisionRecipe(steps=40, batch=6, lr=2e-3, holdout=0.2)
    heads = V.Heads(V.class_embeddings(policy, tok, words))
    target = policy.model.vlm_with_expert.get_vlm_model().text_model.embed_tokens.weight.pow(2).mean(-1).sqrt().mean()
    inside, offsets, visible = V.point_targets(points, V.token_cells(policy))
    before = {k: v.clone() for k, v in policy.state_dict().items()}
    with torch.no_grad():
        start = V.losses(policy, heads, images, inside, offsets, visible, target, recipe)
    camera = np.array(["image", "image2"] * 3)  # scored per camera when the frames come from two
    report = V.train_vision(policy, tok, images, points, np.arange(6), words, recipe, camera=camera)
    assert report["loss_end"] < report["loss_start"]
    assert len(report["after_per_camera"]) == 1  # the one held-out frame's camera: no score without frames
    assert report["held_out_frames"] == 1 and 0 <= report["after"]["cell_accuracy"] <= 1
    after = policy.state_dict()
    changed = {k for k in after if not torch.equal(after[k], before[k])}
    assert changed and all(".vision_model." in k or ".connector." in k for k in changed)
    assert not any(p.requires_grad for p in policy.parameters())  # frozen again: the prefix stays cacheable
    # The trained tower's tokens score the scene's points better than the untrained one's did (fresh heads
    # would not: the tokens themselves moved towards the words' embeddings).
    with torch.no_grad():
        end = V.losses(policy, V.Heads(V.class_embeddings(policy, tok, words)), images, inside, offsets, visible,
                       target, recipe)
    assert end["bce"] < start["bce"]
