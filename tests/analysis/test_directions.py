"""Residual directions (core/analysis/directions.py): build (CAA and gradient), save/load with provenance,
scan against random directions, explain; on the small real-architecture SmolVLA and a tiny LlamaVLA."""

from __future__ import annotations

import json

import pytest
import torch

from core.analysis import direction_scan as S, directions as D
from core.files import LoadError


@pytest.fixture(scope="module")
def frames(tiny_model):
    from core.experiments.frames import gather_frames

    return gather_frames(tiny_model, 2, synthetic=True)


@pytest.fixture(scope="module")
def built(tiny_model, frames):
    torch.set_num_threads(1)
    return {m: D.build_direction(tiny_model, frames, method=m, positions="text", frames_info=dict(source="synthetic"))
            for m in D.METHODS}


def test_build_both_methods(tiny_model, built):
    caa, grad = built["caa"], built["grad"]
    steerable = list(tiny_model.info.steerable_vlm_layers)
    assert caa.layers == grad.layers == steerable
    for l in steerable:
        assert caa.vector(l).shape == (tiny_model.info.d_model,) and caa.norm(l) > 0
        # the gradient direction is saved at the contrast's size, so α means the same for both methods
        assert grad.norm(l) == pytest.approx(caa.norm(l), rel=1e-5)
        assert -1 <= grad.meta["cos_caa"][str(l)] <= 1 and grad.meta["grad_norm"][str(l)] > 0
        assert caa.pcs[l].shape[1] == tiny_model.info.d_model
    assert caa.contrast == ("quickly {t}", "slowly {t}") and caa.hook == "resid_pre" and caa.frames["n"] == 2
    with pytest.raises(ValueError, match="method 'pca'"):
        D.build_direction(tiny_model, [], method="pca")
    with pytest.raises(ValueError, match="positions 'middle'"):
        D.build_direction(tiny_model, [], positions="middle")


def test_saved_direction_round_trips_with_provenance(built, tmp_path):
    d = built["grad"]
    p = D.save_direction(d, tmp_path / "g.safetensors")
    info = json.loads(p.with_suffix(".json").read_text())
    for key in ("layers", "hook_point", "method", "metric", "contrast", "positions", "frames", "norms", "meta",
                "tensors_sha256"):
        assert key in info
    assert info["meta"]["policy_sha256"] and info["frames"]["source"] == "synthetic"
    back = D.load_direction(str(p))
    assert back.layers == d.layers and all(torch.equal(back.vector(l), d.vector(l)) for l in d.layers)
    assert all(torch.equal(back.pcs[l], d.pcs[l]) for l in d.layers)
    assert (back.method, back.contrast, back.positions, back.frames, back.meta) == (d.method, d.contrast, d.positions,
                                                                                    d.frames, d.meta)
    with pytest.raises(ValueError, match="has no layer 9"):
        back.vector(9)
    # a JSON that does not belong to the tensors, or no JSON at all: one line naming the file
    info["tensors_sha256"] = "0" * 64
    p.with_suffix(".json").write_text(json.dumps(info))
    with pytest.raises(LoadError, match="do not match"):
        D.load_direction(str(p))
    p.with_suffix(".json").unlink()
    with pytest.raises(LoadError, match="missing"):
        D.load_direction(str(p))
    with pytest.raises(FileNotFoundError, match="direction 'nope' not found"):
        D.load_direction("nope")


def test_scan_rows_and_random_draws(tiny_model, built, frames):
    d = built["caa"]
    df = S.scan(tiny_model, d, frames[:1], alphas=(-4, 4), n_random=3)
    assert len(df) == 2 * len(d.layers) and set(df.columns) >= {"layer", "alpha", "effect", "ratio", "rand_mean",
                                                                "rand_sd", "z"}
    assert df["rand_sd"].gt(0).all() and df["z"].notna().all()
    assert S.best_layer(df) in d.layers
    # row j of the scan's random directions is draw j of random-dir: the same vector
    a = D.random_direction(d, d.layers[0], 2)
    assert torch.equal(a, D.random_direction(d, d.layers[0], 2)) and not torch.equal(a, D.random_direction(d, d.layers[0], 1))
    with pytest.raises(ValueError, match="n_random=1"):
        S.scan(tiny_model, d, frames, n_random=1)


def test_explain(tiny_model, built):
    from core.analysis.direction_explain import explain

    ex = explain(tiny_model, built["caa"], 1, k=4, sae=None)
    assert len(ex["logit_lens"]["pos"]) == 4 and len(ex["top_neurons"]) == 4
    assert all(-1 <= r["cos"] <= 1 for r in ex["top_neurons"]) and ex["sae"] is None


def test_text_positions_on_a_llama_vla(tmp_path):
    """The positions come from the model's own layout: LlamaVLA has image tokens, then the prompt, no state."""
    from core.models.llama_vla.model import tiny_llama_vla
    from core.steering import apply_steers

    m = tiny_llama_vla()
    d = D.Direction({1: torch.randn(m.info.d_model)}, name="r")
    p = D.save_direction(d, tmp_path / "r.safetensors")
    obs = m.example_observation()

    def read(spec):
        with apply_steers(m, spec), m.run_with_cache(["vlm.L1.resid_pre"]) as cache:
            m.run_prefix(obs)
        return cache["vlm.L1.resid_pre"][0][0]

    base, out = read(None), read(f"dir:L1:v={p}@2[pos=text]")
    layout = m.prefix_layout()
    assert layout["state"].start == layout["state"].stop and layout["text"].stop == base.shape[0]
    img = layout["image"]
    assert torch.equal(out[img], base[img])
    torch.testing.assert_close(out[layout["text"]] - base[layout["text"]],
                               (2 * d.vector(1)).expand(base.shape[0] - img.stop, -1), atol=1e-5, rtol=1e-5)


def test_cli_build_scan_explain(tiny_smolvla_dir, tmp_path, capsys):
    from core.cli import main

    out = tmp_path / "cli.safetensors"
    model = ["--model", str(tiny_smolvla_dir)]
    assert main(["direction", "build", "--name", str(out), "--synthetic", "--frames", "1", "--layers", "1,2",
                 "--json", *model]) == 0
    built = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert built["layers"] == [1, 2] and built["method"] == "caa" and built["frames"]["source"] == "synthetic"
    assert main(["direction", "scan", str(out), "--synthetic", "--frames", "1", "--random", "2", "--alphas", "3",
                 "--json", *model]) == 0
    scanned = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert len(scanned["rows"]) == 2 and scanned["best_layer"] in (1, 2)
    assert main(["direction", "explain", str(out), "--layer", "1", "--top", "3", "--sae", "none", *model]) == 0
    assert "logit lens pos:" in capsys.readouterr().out
    # bad input: one line naming the value, no traceback
    assert main(["direction", "scan", "nosuch", *model]) == 2
    assert main(["direction", "explain", str(out), "--layer", "0", *model]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-2].startswith("vlalens direction: error: direction 'nosuch' not found")
    assert err[-1].startswith("vlalens direction: error: direction") and "has no layer 0" in err[-1]
