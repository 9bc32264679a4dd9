"""Residual directions (core/analysis/directions.py): build (CAA and gradient), save/load with provenance,
scan against random directions, explain; on the small real-architecture SmolVLA and a tiny LlamaVLA."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from core.analysis import direction_scan as S, directions as D
from core.analysis.attribution import metric_fn, task_of, with_task
from core.analysis.contrasts import base_instruction
from core.files import LoadError
from core.models.hooks import chunk_noise
from core.steering import apply_steers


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


def test_saved_direction_round_trips_with_provenance(tiny_model, built, tmp_path):
    from core.experiments.provenance import provenance

    d = built["grad"]
    p = D.save_direction(d, tmp_path / "g.safetensors")
    info = json.loads(p.with_suffix(".json").read_text())
    for key in ("layers", "hook_point", "method", "metric", "contrast", "positions", "frames", "norms", "meta",
                "tensors_sha256"):
        assert key in info
    assert info["meta"]["policy_sha256"] and info["frames"]["source"] == "synthetic"
    assert info["meta"]["policy_sha256"] == provenance(tiny_model)["policy_sha256"]  # as a results row hashes it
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


def test_scan_rows_and_random_draws(tiny_model, built, frames, tmp_path):
    d = built["caa"]
    df = S.scan(tiny_model, d, frames[:1], alphas=(-4, 4), n_random=3)
    assert len(df) == 2 * len(d.layers) and set(df.columns) >= {"layer", "alpha", "effect", "ratio", "rand_mean",
                                                                "rand_sd", "z"}
    assert df["rand_sd"].gt(0).all() and df["z"].notna().all()
    assert S.best_layer(df) in d.layers
    # the scan's random directions are draws 0..2 of random-dir: their effects, each run as that steer alone
    p = D.save_direction(d, tmp_path / "caa.safetensors")
    fn, noise = metric_fn("speed"), chunk_noise(tiny_model, 0)
    plain = with_task(frames[0], base_instruction(task_of(frames[0])))

    def speed(spec):
        with torch.no_grad(), apply_steers(tiny_model, spec):
            return float(fn(torch.as_tensor(np.asarray(tiny_model.predict_chunk(plain, noise=noise)))))

    m0 = speed(None)
    for l in d.layers:
        effects = [speed(f"random-dir:L{l}:~{p}@4#{j}[pos=text]") - m0 for j in range(3)]
        row = df[(df["layer"] == l) & (df["alpha"] == 4)].iloc[0]
        tol = 1e-3 * max(map(abs, effects))  # batched vs one at a time: other GEMM shapes
        assert row["rand_mean"] == pytest.approx(np.mean(effects), abs=tol)
        assert row["rand_sd"] == pytest.approx(np.std(effects, ddof=1), abs=tol)
    draws = [D.random_direction(d, d.layers[0], j) for j in range(2)]
    assert not torch.equal(draws[0], draws[1]) and float(draws[0].norm()) == pytest.approx(d.norm(d.layers[0]), rel=1e-5)
    with pytest.raises(ValueError, match="n_random=1"):
        S.scan(tiny_model, d, frames, n_random=1)


def test_caa_is_the_mean_prompt_difference_by_hand():
    """v_l = mean over frames of the aligned difference of R_l under "quickly …" and "slowly …", read here with
    run_with_cache and aligned by the tokens' own strings: on LlamaVLA's byte tokens the two prompts differ in
    length ("quick" 5 bytes, "slow" 4), so the shared leading and trailing tokens pair one to one and the
    differing span counts as one row; "+" is the first prompt of the contrast."""
    from core.models.llama_vla.model import tiny_llama_vla

    m = tiny_llama_vla()
    frames = [m.example_observation("pick up the soup", seed=0), m.example_observation("open the drawer", seed=1)]
    layout = m.prefix_layout  # read after a prefix pass: the text slice is the prompt's

    def rows_and_tokens(obs, text, l, pos):
        name = f"vlm.L{l}.resid_pre"
        with m.run_with_cache([name]) as cache:
            m.run_prefix({**obs, "task": text})
        r, sl = cache[name][0][0], layout()["text"]  # one prompt, no padding: every row is valid
        toks = m.text_tokens()
        if pos == "text":
            return r[sl], toks
        return r, ["<image>"] * sl.start + toks + ["<after>"] * (len(r) - sl.stop)

    def by_hand(rp, tp, rn, tn):
        a = next(i for i, (x, y) in enumerate(zip(tp, tn)) if x != y)
        b = next(i for i, (x, y) in enumerate(zip(tp[::-1][: len(tn) - a], tn[::-1][: len(tp) - a])) if x != y)
        pairs = [rp[i] - rn[i] for i in range(a)] + [rp[-1 - i] - rn[-1 - i] for i in range(b)]
        pairs.append(rp[a:len(rp) - b].mean(0) - rn[a:len(rn) - b].mean(0))
        return torch.stack(pairs).mean(0)

    for pos in ("text", "all"):
        d = D.build_direction(m, frames, contrast=("quickly {t}", "slowly {t}"), layers=[1, 2], positions=pos)
        for l in (1, 2):
            want = sum(by_hand(*rows_and_tokens(o, f"quickly {o['task']}", l, pos),
                               *rows_and_tokens(o, f"slowly {o['task']}", l, pos)) for o in frames) / len(frames)
            torch.testing.assert_close(d.vector(l), want, atol=1e-6, rtol=1e-5)


def test_grad_build_on_a_llama_vla_reads_every_decoding_pass(tmp_path):
    """LlamaVLA's hooks fire once per decoding pass; the gradient direction sums ∂m/∂R over the positions of every
    pass that a steer at those positions edits. Oracle: the metric's slope along v under that very steer,
    by central differences, is grad_norm · ‖v‖ (v = g/‖g‖ · ‖v_caa‖, so dm/dα = g·v)."""
    from core.models.llama_vla.model import tiny_llama_vla

    m = tiny_llama_vla()
    obs = m.example_observation()
    fn = metric_fn("speed")
    plain = with_task(obs, base_instruction(task_of(obs)))
    for pos in ("all", "text"):  # "all" holds the decoding passes' tokens too, "text" the prefix pass's only
        d = D.build_direction(m, [obs], method="grad", layers=[1, 2], positions=pos)
        p = D.save_direction(d, tmp_path / f"grad_{pos}.safetensors")
        for l in (1, 2):
            def speed(alpha):
                with torch.no_grad(), apply_steers(m, f"dir:L{l}:v={p}@{alpha}[pos={pos}]"):
                    return float(fn(m.action_chunk(plain)))

            slope = (speed(0.1) - speed(-0.1)) / 0.2
            assert slope == pytest.approx(d.meta["grad_norm"][str(l)] * d.norm(l), rel=1e-2), (pos, l)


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


OFFSETS = {"alphabet_soup_1": np.array([0.0, -0.2, -0.1], np.float32), "milk_1": np.array([0.3, 0.0, 0.0], np.float32)}


def test_toward_metric_reads_each_frames_scene():
    """toward:OBJ: the chunk's mean step along OBJ's direction from the gripper at that frame (+ = towards)."""
    from core.analysis.attribution import at_frame
    from core.sim.objects import OFFSETS_KEY

    chunk = torch.zeros(16, 7)
    chunk[:, 0] = 0.5  # every step +x: towards the milk, across the soup's direction
    frame = {OFFSETS_KEY: OFFSETS}
    assert float(at_frame(metric_fn("toward:milk"), frame)(chunk)) == pytest.approx(0.5)
    assert float(at_frame(metric_fn("toward:alphabet_soup"), frame)(chunk)) == pytest.approx(0.0)
    chunk[:, 1] = -0.5  # and -y: half of it towards the soup
    assert float(at_frame(metric_fn("toward:alphabet soup"), frame)(chunk)) == pytest.approx(0.5 * 0.2 / 0.05 ** 0.5)
    with pytest.raises(ValueError, match="needs frames from the simulator"):
        at_frame(metric_fn("toward:milk"), {"task": ["x"]})
    with pytest.raises(ValueError, match="no 'ketchup' in this scene; its objects are alphabet_soup, milk"):
        at_frame(metric_fn("toward:ketchup"), frame)
    with pytest.raises(ValueError, match="toward:OBJ"):
        metric_fn("towards")


def test_object_direction_builds_and_scans_on_toward(tiny_model, frames):
    """An object contrast ("… the milk …" vs the task's own object) builds a CAA direction, whatever the names'
    token lengths; scanning it on toward:milk runs per frame; attribution patching refuses the unequal pair."""
    from core.analysis.attribution import attribute
    from core.sim.objects import OFFSETS_KEY

    scene = [{**f, OFFSETS_KEY: OFFSETS} for f in frames]
    d = D.build_direction(tiny_model, scene, metric="toward:milk", layers=[1], positions="text",
                          frames_info=dict(source="synthetic"))
    assert d.metric == "toward:milk" and tuple(d.contrast) == ("{t|milk}", "{t}") and d.norm(1) > 0
    df = S.scan(tiny_model, d, scene, alphas=(-5, 5), n_random=2, layers=[1])
    assert df.attrs["metric"] == "toward:milk" and len(df) and np.isfinite(df.attrs["metric_plain"])
    assert df.attrs["metric_pos"] != df.attrs["metric_neg"]  # the name moves the chunk
    with pytest.raises(ValueError, match="tokenise to .* tokens: attribution patching pairs positions"):
        attribute(tiny_model, "toward:milk", scene[:1], layers=[1])


def test_caa_of_unequal_prompts_pairs_the_shared_tokens():
    """"the milk" vs "the alphabet soup": shared tokens pair one to one, the names' spans count as one row each,
    so a shared token of huge norm (an attention-sink row) cancels instead of swamping the direction."""
    d = 4
    sink, a, b = torch.full((d,), 1000.0), torch.ones(d), torch.zeros(d)
    e_pos = torch.tensor([[0.0], [1.0], [5.0], [9.0]])  # tokens: sink, "the", "milk", "in"
    e_neg = torch.tensor([[0.0], [1.0], [6.0], [7.0], [9.0]])  # sink, "the", "alphabet", "soup", "in"
    r_pos = torch.stack([sink, b, a * 3, b])
    r_neg = torch.stack([sink, b, a, a, b])
    v = D.aligned_difference(r_pos, r_neg, e_pos, e_neg)
    torch.testing.assert_close(v, (3 - 1) * a / 4)  # rows: sink 0, "the" 0, "in" 0, span 3 - 1; mean over 4
    naive = r_pos.mean(0) - r_neg.mean(0)
    assert naive.abs().max() > 40  # the plain difference of means: 1000 · (1/4 − 1/5) of sink
    torch.testing.assert_close(D.aligned_difference(r_pos[:4], r_neg[:4], e_pos, e_neg[:4]), r_pos.mean(0) - r_neg[:4].mean(0))
