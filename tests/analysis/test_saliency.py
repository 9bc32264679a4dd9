"""Image saliency and token-type attribution where the answer is known: a LlamaVLA whose vision tower
passes one image patch and blanks the rest, and the prefix layouts of both adapters."""

import numpy as np
import pytest
import torch
from torch import nn

from core.analysis import saliency as S
from core.analysis.token_attribution import attribute_tokens, by_kind

# The one image token (row 3, col 2 of the 4×4 grid) the action can depend on; the tokens after it would
# attend to it (causal decoder) and so differ from the blank ones in attention.
KEEP = 14


class OnePatch(nn.Module):
    """ConvStem's tokens with every token but KEEP replaced by zeros: the decoder sees one patch only."""

    def __init__(self, stem):
        super().__init__()
        self.stem = stem

    def forward(self, img):
        r, c = divmod(KEEP, 4)  # 64 px / 4 cells = one 16-px patch per token
        pixels = torch.zeros_like(img)
        pixels[..., 16 * r:16 * (r + 1), 16 * c:16 * (c + 1)] = 1.0
        x = self.stem(img * pixels) * 4.0  # the stem mixes neighbouring patches: feed it the one patch only
        keep = torch.zeros(x.shape[1], 1, device=x.device)
        keep[KEEP] = 1.0
        return x * keep


@pytest.fixture(scope="module")
def one_patch_model():
    from core.models.llama_vla import tiny_llama_vla

    m = tiny_llama_vla(hidden=64, layers=3, image_size=64, seed=1)
    m.vision = OnePatch(m.vision).eval()
    return m


def frames(model, n):
    return [model.example_observation(seed=i) for i in range(n)]


def metric(chunk):  # the first action dimension: smooth in the surrogate, and moved by the image
    return chunk[..., 0].mean() * 100


def test_maps_find_the_one_patch(one_patch_model):
    m = one_patch_model
    for obs in frames(m, 2):
        s = S.frame_saliency(m, obs, metric, ig_steps=8)
        assert set(s.maps) == {"gradient", "occlusion", "attention"}
        r, c = divmod(KEEP, 4)
        for method in ("gradient", "occlusion"):
            grid = np.abs(s.maps[method])
            assert grid.shape == (4, 4)
            assert grid[r, c] > 0, method
            assert np.count_nonzero(grid) == 1, (method, grid)  # nothing else moves the action
        att = s.maps["attention"]
        # blank tokens stay zero through every layer (no biases), so get equal attention: the one real
        # token is the one that differs (the last token after it reads it, so is left out)
        others = att.ravel()[:KEEP]
        assert np.ptp(others) < 1e-8 and abs(att[r, c] - others[0]) > 1e-6
        # integrated gradients' completeness: attributions sum to the metric change from the baseline
        assert s.ig_delta < 0.05 * max(abs(s.maps["gradient"]).sum(), 1e-6)


def test_check_counts_a_map_only_above_random(one_patch_model):
    m = one_patch_model
    fs = frames(m, 4)
    maps = [S.frame_saliency(m, o, metric, methods=["gradient", "attention"], noise_seed=i, ig_steps=4)
            for i, o in enumerate(fs)]
    # A map that points away from the patch: deleting or inserting its top cells changes nothing.
    for s in maps:
        s.maps["wrong"] = np.where(np.arange(16).reshape(4, 4) == KEEP, 0.0, 1.0 + np.arange(16).reshape(4, 4))
    checks = S.faithfulness(m, fs, maps, metric, ks=(1, 2), draws=6)
    assert list(checks) == ["deletion", "insertion"]
    f = S.metric_of(metric)
    for test, by_base in checks.items():
        assert {b: c.own for b, c in by_base.items()} == {"grey": True, "blur": False}
        for b, c in by_base.items():
            assert c.top["gradient"].shape == (4, 2) and c.random.shape == (4, 2, 6)
            assert c.summary["gradient"]["faithful"] and c.summary["gradient"]["ci"][0] > 0, (test, b)
            assert not c.summary["wrong"]["faithful"] and c.summary["wrong"]["excess"] < 0, (test, b)
            assert np.all(c.top["wrong"] == 0), (test, b)
            # The model sees the one patch only, so deleting it from the frame and inserting it into the
            # baseline image both move the metric by |metric(frame) − metric(baseline image)|.
            for i, o in enumerate(fs):
                img = S._image(o, "observation.images.image")
                with torch.no_grad():
                    gap = abs(float(f(m.action_chunk({**o, "observation.images.image": img}, None)))
                              - float(f(m.action_chunk({**o, "observation.images.image": S.baseline_image(img, b)},
                                                       None))))
                np.testing.assert_allclose(c.top["gradient"][i, 0], gap, rtol=1e-5, atol=1e-9)


def test_check_computes_its_own_metric(tiny_model):
    """Maps made with other noise than the check's give the same curves: the check computes the unedited
    frame's metric itself, with the noise it scores with. On SmolVLA (which denoises) the noise moves the
    chunk, so reading the maps' metric instead would add |metric(noise a) − metric(noise b)| to every |Δ|."""
    from core.experiments.frames import gather_frames
    from core.models.hooks import chunk_noise

    m = tiny_model
    fs = gather_frames(m, 2, synthetic=True)
    camera = S.camera_of(m, None)
    assert S.token_grid(m, fs[0], camera) == 1  # one cell: deleting or inserting it swaps the whole image
    runs = []
    for offset in (0, 5):
        maps = [S.frame_saliency(m, o, "speed", ["attention"], noise_seed=offset + i) for i, o in enumerate(fs)]
        runs.append(S.faithfulness(m, fs, maps, "speed", ks=(1,), draws=1))
    f = S.metric_of("speed")
    for test in S.TESTS:
        for b in S.BASELINES:
            a, c = runs[0][test][b], runs[1][test][b]
            assert np.array_equal(a.top["attention"], c.top["attention"]), (test, b)
            for i, o in enumerate(fs):
                img = S._image(o, camera)
                with torch.no_grad():
                    gap = abs(float(f(m.action_chunk({**o, camera: img}, chunk_noise(m, i))))
                              - float(f(m.action_chunk({**o, camera: S.baseline_image(img, b)}, chunk_noise(m, i)))))
                assert gap > 0
                np.testing.assert_allclose(c.top["attention"][i, 0], gap, rtol=1e-5, atol=1e-9)


def test_token_attribution_sums_and_causal_image(one_patch_model):
    """Groups sum to each layer's total; in a decoder whose image tokens come before the prompt, a text
    contrast cannot reach the image tokens (causal attention): their attribution is exactly 0."""
    m = one_patch_model
    df = attribute_tokens(m, "speed", frames(m, 2), contrast=("fast {t}", "slow {t}"))
    for _, rows in df.groupby("layer"):
        np.testing.assert_allclose(rows["attribution"].sum(), rows["total"].iloc[0], rtol=1e-6, atol=1e-12)
    kinds = by_kind(df)
    assert (kinds[kinds["kind"] == "image"]["attribution"] == 0).all()
    assert any(g.endswith("fast|slow") for g in df["group"])


def test_token_attribution_smolvla_layer0_only_words(tiny_model):
    """SmolVLA's prefix is bidirectional, but at layer 0's input only the embeddings differ: the contrast's
    whole attribution sits on the changed word there, and spreads to image and state tokens deeper."""
    from core.experiments.frames import gather_frames

    fs = gather_frames(tiny_model, 2, synthetic=True)
    df = attribute_tokens(tiny_model, "speed", fs, contrast=("quickly {t}", "slowly {t}"))
    l0 = df[df["layer"] == 0].set_index("group")["attribution"]
    changed = [g for g in l0.index if "|" in g]
    assert changed and all(abs(l0[g]) > 0 for g in changed)
    assert (l0.drop(changed) == 0).all()
    deeper = by_kind(df[df["layer"] == df["layer"].max()])
    assert (deeper[deeper["kind"] != "text"]["attribution"].abs() > 0).any()


def test_bad_inputs(one_patch_model):
    with pytest.raises(ValueError, match="saliency method \\['heat'\\].*gradient, occlusion, attention"):
        S.check_methods(["heat"])
    with pytest.raises(ValueError, match="camera 'wrist'.*image"):
        S.camera_of(one_patch_model, "wrist")
    with pytest.raises(ValueError, match="action:x"):
        S.metric_of("action:x")
    with pytest.raises(ValueError, match="baseline 'white'"):
        S.baseline_image(torch.zeros(1, 3, 8, 8), "white")
    obs = one_patch_model.example_observation(seed=0)
    grey, blur = (S.FrameSaliency("observation.images.image", 0.0, {"attention": np.zeros((4, 4))}, baseline=b)
                  for b in ("grey", "blur"))
    with pytest.raises(ValueError, match="baselines \\['blur', 'grey'\\]: expected one"):
        S.faithfulness(one_patch_model, [obs, obs], [grey, blur], metric)
    with pytest.raises(ValueError, match="1 frames but 2 maps"):
        S.faithfulness(one_patch_model, [obs], [grey, grey], metric)
    with pytest.raises(ValueError, match="k=17: the grid has only 16 cells"):
        S.faithfulness(one_patch_model, [obs], [grey], metric, ks=(1, 17))


def test_cli_saliency_and_attribute_by_token(tmp_path, capsys):
    """Both commands end to end on a LlamaVLA checkpoint dir (the contract, not SmolVLA internals)."""
    import json

    from core.cli import main
    from core.models.llama_vla import save_llama_vla, tiny_llama_vla

    ckpt = save_llama_vla(tiny_llama_vla(hidden=64, layers=2, image_size=32), tmp_path / "ckpt")
    out = tmp_path / "sal"
    assert main(["saliency", "--model", str(ckpt), "--synthetic", "--frames", "2", "--ig-steps", "2", "--ks", "1",
                 "--draws", "2", "--png", "1", "--out", str(out), "--metric", "action:0"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_frames"] == 2 and summary["baseline"] == "grey"
    for test in ("deletion", "insertion"):
        assert {b: c["own"] for b, c in summary[test].items()} == {"grey": True, "blur": False}
        assert set(summary[test]["blur"]["maps"]) == {"gradient", "occlusion", "attention"}
    assert sorted(p.name for p in out.glob("*.png")) == [f"frame0_{m}.png" for m in ("attention", "gradient", "occlusion")]
    from core.experiments.figures import build_figures

    assert [p.name for p in build_figures([str(out)], out=tmp_path / "img")] == ["saliency_action0.png"]
    maps = np.load(out / "maps.npz")
    assert maps["gradient"].shape == (2, 2, 2) and maps["insertion_blur_random"].shape == (2, 1, 2)
    capsys.readouterr()
    assert main(["attribute", "--by", "token", "--model", str(ckpt), "--synthetic", "--frames", "1", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert {k["kind"] for k in res["kinds"]} == {"image", "text"} and res["meta"]["n_frames"] == 1


def test_object_cell_reads_x_right_y_down():
    from core.experiments.grounding import object_cell

    assert object_cell((0.1, 0.1), 4) == 0 and object_cell((0.9, 0.1), 4) == 3 and object_cell((0.1, 0.9), 4) == 12
    assert object_cell((-1.0, -1.0), 4) is None and object_cell((1.0, 0.5), 4) is None  # out of view


def test_grounding_ranks_the_named_objects_cell(tmp_path, capsys):
    """The real policy and simulator, one frame: the named object's cell and its rank in the occlusion map of
    toward:OBJ agree with the map's top cell, and the command writes its rows and summary."""
    import json

    import pandas as pd

    from core.cli import main

    out = tmp_path / "g"
    assert main(["grounding", "--inits", "40:41", "--objects", "milk_1", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    rows = pd.read_csv(out / "grounding.csv")
    assert len(rows) == 1 and summary["n"] + summary["out_of_view"] == 1 and summary["cells"] == 16
    r = rows.iloc[0]
    assert r["named"] == "milk_1" and 0 <= r["cell"] < 16 and 1 <= r["rank"] <= 16
    assert (r["rank"] == 1) == bool(r["top_is_named"]) and not (r["top_is_named"] and r["top_is_other"])
    assert r["drop_top"] >= r["drop_named"] and summary["chance_rank"] == 8.5
    assert main(["grounding", "--inits", "40:41", "--objects", "ketchup_1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("vlalens grounding: error: objects: 'ketchup_1' is invalid: expected names from alphabet_soup_1")
