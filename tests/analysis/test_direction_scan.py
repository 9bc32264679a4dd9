"""The direction scan's empirical rank p, on effects whose order is known by construction and on the tiny
SmolVLA with a direction planted at one layer: the metric's own gradient there, random vectors elsewhere."""

import json

import numpy as np
import pytest
import torch

from core.analysis.direction_scan import best_layer, layer_scores, plot_scan, rank_p, scan
from core.analysis.directions import Direction

PLANTED = 1  # the layer whose vector is the metric's gradient


def test_rank_p_pays_for_choosing_the_layer():
    """Two layers, α −1 and +1, the direction (member 0) and 4 random draws. The direction stands out at layer 1 by
    5 (the α's way), draw 3 at layer 0 by 10 over the same background: the direction's best layer is 1, and one
    of the 4 random directions' best layers (draw 3's, layer 0) beats it, so p = (1 + 1) / (1 + 4). Layer 1
    alone it would have been 1/5."""
    background = np.array([0.0, 1.0, -1.0, 0.5, -0.5])
    effects = np.tile(background, (2, 2, 1))  # [layer, alpha, member]
    effects[1, :, 0] = background[3] + np.array([-5.0, 5.0])  # swap roles: the same others at both layers
    effects[1, :, 3] = background[0]
    effects[0, :, 3] = background[0] + np.array([-10.0, 10.0])
    effects[0, :, 0] = background[3]
    best, p = rank_p(effects, [-1.0, 1.0])
    assert best == 1 and p == pytest.approx(2 / 5)
    assert rank_p(effects[1:], [-1.0, 1.0]) == (0, pytest.approx(1 / 5))
    flat = effects.copy()
    flat[:, :, 1:] = 0.0  # random directions that all do the same: no spread, no z, no p
    assert np.isnan(rank_p(flat, [-1.0, 1.0])[1])


@pytest.fixture(scope="module")
def planted(tiny_model):
    """A direction that is the speed metric's gradient at the text tokens at layer PLANTED (the largest
    first-order effect any vector of its norm can have there) and random vectors of the same norm elsewhere."""
    from core.analysis.attribution import metric_fn, metric_pass, with_task
    from core.analysis.contrasts import base_instruction
    from core.experiments.frames import gather_frames
    from core.models.hooks import chunk_noise, hook_name

    m = tiny_model
    frames = gather_frames(m, 1, synthetic=True)
    obs = with_task(frames[0], base_instruction(frames[0]["task"][0]))
    name = hook_name("vlm", PLANTED, "resid_pre")
    _, out = metric_pass(m, obs, metric_fn("speed"), chunk_noise(m, 0), [name])
    act, grad, mask = out[name]
    text = torch.zeros(len(mask), dtype=torch.bool)
    text[m.prefix_layout()["text"]] = True
    g = grad[text & mask.bool()].sum(0)
    norm = 0.02 * float(act[mask.bool()].norm(dim=-1).mean())
    gen = torch.Generator().manual_seed(0)
    vectors = {l: torch.randn(m.info.d_model, generator=gen) for l in m.info.steerable_vlm_layers}
    vectors[PLANTED] = g
    d = Direction({l: v / v.norm() * norm for l, v in vectors.items()}, positions="text", name="planted")
    return scan(m, d, frames, alphas=(-5, 5), n_random=10, positions="text")


def test_scan_ranks_the_planted_layer_first_among_random_directions(planted):
    df = planted
    assert best_layer(df) == df.attrs["best_layer"] == PLANTED
    assert df.attrs["best_p"] == pytest.approx(1 / 11)  # its best beats every random direction's best
    rows = df[df["layer"] == PLANTED]
    assert np.allclose(rows["p"], 1 / 11) and (rows["z"] * np.sign(rows["alpha"]) > 3).all()
    others = df[df["layer"] != PLANTED]
    assert (others["p"] > 1 / 11).any()  # random vectors do not beat all ten of their random directions
    assert layer_scores(df).idxmax() == PLANTED


def test_plot_labels_the_band_as_the_random_directions_spread(planted, tmp_path):
    fig = json.loads(plot_scan(planted, tmp_path / "scan.json").read_text())
    names = [t["name"] for t in fig["data"]]
    bands = [n for n in names if "random" in n]
    assert len(bands) == 2 and all("10 random directions (iso): mean + 2 sd the prompt's way" in n and "not a test" in n for n in bands)
    assert "rank p = 0.091" in fig["layout"]["title"]["text"]
