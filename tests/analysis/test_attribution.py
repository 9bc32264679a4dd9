"""Attribution patching on the tiny real-architecture SmolVLA: the linear estimate against finite
differences of the real metric, the sign against real add steers, the CLI's rows and its errors."""

from __future__ import annotations

import json

import pytest
import torch

from core import cli
from core.analysis import attribution as A, patching as P
from core.analysis.contrasts import contrast_prompts
from core.experiments.frames import gather_frames
from core.models.hooks import chunk_noise
from core.steering import apply_steers

TASK = "pick up the alphabet soup and place it in the basket"


@pytest.fixture(scope="module")
def frames(tiny_model):
    return gather_frames(tiny_model, 2, synthetic=True)


@pytest.fixture(scope="module")
def ranked(tiny_model, frames):
    return A.attribute(tiny_model, "speed", frames)


def metric_on(model, obs, text, noise, hooks=(), steer=None, metric="speed"):
    with torch.no_grad(), apply_steers(model, steer), model.hooks(list(hooks)):
        return float(A.METRICS[metric](model.action_chunk(A.with_task(obs, text), noise)))


def set_neuron(index, values):
    def fn(act, ctx):
        out = act.clone()
        out[0, :, index] = values
        return out

    return fn


def test_contrast_prompts_replace_a_recorded_manner():
    assert contrast_prompts("slowly " + TASK) == ("quickly " + TASK, "slowly " + TASK)
    assert contrast_prompts(TASK + ", lifting it high", ("move fast: ", "{t} slowly")) == \
        ("move fast: " + TASK, TASK + " slowly")


def test_rows_are_ranked_and_complete(tiny_model, ranked):
    info = tiny_model.info
    assert len(ranked) == len(info.steerable_vlm_layers) * info.d_mlp
    assert ranked["score"].is_monotonic_decreasing
    assert set(ranked["sign"]) <= {-1, 1} and ranked["kind"].eq("neuron").all()
    assert ranked["sign_agree"].between(0, 1).all() and ranked["sign_agree"].isin([0, 0.25, 0.5, 0.75, 1]).all()
    assert (ranked["score"] == ranked["attribution"].abs()).all()
    assert ranked["attribution"].abs().max() > 0
    assert ranked.attrs["metric_pos"] != ranked.attrs["metric_neg"]  # the contrast moves the metric at all


def test_attribution_equals_finite_differences(tiny_model, frames, ranked):
    """The metric with neuron i set to a⁻ + t·(a⁺ − a⁻): its slope at t = 0 is the attribution; with
    a uniform add e at every position, its slope is the gradient sum (averaged over both prompts).
    fp32 central differences: the metric (~0.5) rounds at ~6e-8, so a difference quotient over 2h
    carries ~1e-7/h of round-off. Along Δ (tiny model: |Δ| ~ 0.03, attributions ~1e-5) take h = 1,
    where the truncation (third derivative along one neuron) measured < 1 %; the uniform add moves the
    metric far more: h = 0.1, truncation measured < 0.1 %. Tolerance: round-off bound + 2 % / + 1 %."""
    obs = frames[0]
    per_frame = A.attribute(tiny_model, "speed", [obs]).set_index(["layer", "neuron"])
    pos, neg = contrast_prompts(A.task_of(obs))
    noise = chunk_noise(tiny_model, 0)
    top = ranked.head(3)[["layer", "neuron"]].values.tolist()
    for k, (layer, i) in enumerate(top + [[0, 5], [2, 77]]):
        name = f"vlm.L{layer}.mlp.act"
        a_pos = A.prefix_acts(tiny_model, A.with_task(obs, pos), [name])[0][name][:, i]
        a_neg = A.prefix_acts(tiny_model, A.with_task(obs, neg), [name])[0][name][:, i]
        row = per_frame.loc[(layer, i)]
        if k < len(top):  # elsewhere the attribution is at round-off level
            h = 1.0
            f = [metric_on(tiny_model, obs, neg, noise, [(name, set_neuron(i, a_neg + t * (a_pos - a_neg)))])
                 for t in (h, -h)]
            fd = (f[0] - f[1]) / (2 * h)
            assert abs(row["attribution"]) > 1e-6
            assert abs(fd - row["attribution"]) < 3e-7 + 2e-2 * abs(fd), (layer, i, fd, row["attribution"])
        h = 0.1
        g = [sum(metric_on(tiny_model, obs, text, noise, [(name, set_neuron(i, a + e))]) for text, a in
                 ((pos, a_pos), (neg, a_neg))) / 2 for e in (h, -h)]
        fd_g = (g[0] - g[1]) / (2 * h)
        assert abs(fd_g - row["grad"]) < 3e-6 + 1e-2 * abs(fd_g), (layer, i, fd_g, row["grad"])


def test_add_steer_in_sign_direction_raises_the_metric(tiny_model, frames, ranked):
    """A real `add` steer of sign·α at all positions raises the metric, −sign·α lowers it (both
    prompts of every frame, same noise), for the neurons with the largest gradient."""
    alpha = 0.5
    for r in ranked.reindex(ranked["grad"].abs().sort_values(ascending=False).index).head(3).itertuples():
        deltas = []
        for k, obs in enumerate(frames):
            noise = chunk_noise(tiny_model, k)
            for text in contrast_prompts(A.task_of(obs)):
                base = metric_on(tiny_model, obs, text, noise)
                up = metric_on(tiny_model, obs, text, noise, steer=f"add:L{r.layer}:{r.neuron}@{r.sign * alpha}")
                down = metric_on(tiny_model, obs, text, noise, steer=f"add:L{r.layer}:{r.neuron}@{-r.sign * alpha}")
                deltas.append((up - base, down - base))
        mean_up = sum(d[0] for d in deltas) / len(deltas)
        mean_down = sum(d[1] for d in deltas) / len(deltas)
        assert mean_up > 0 > mean_down, (r.ref, mean_up, mean_down)


def test_actdiff_rank_is_the_mean_activation_difference(tiny_model, frames):
    df = A.attribute(tiny_model, "speed", frames, rank="actdiff", layers="1")
    name = "vlm.L1.mlp.act"
    want = 0
    for obs in frames:
        pos, neg = contrast_prompts(A.task_of(obs))
        (a_pos, _), (a_neg, mask) = (A.prefix_acts(tiny_model, A.with_task(obs, t), [name]) for t in (pos, neg))
        want = want + (a_pos[name] - a_neg[name])[mask].mean(0) / len(frames)
    got = df.sort_values("neuron")
    torch.testing.assert_close(torch.tensor(got["act_diff"].to_numpy(), dtype=torch.float32), want)
    assert (got["sign"].to_numpy() == torch.where(want < 0, -1, 1).numpy()).all()
    assert df["attribution"].isna().all() and df["layer"].eq(1).all()


def test_grad_rank_orders_by_steer_sensitivity(tiny_model, frames, ranked):
    by_grad = A.attribute(tiny_model, "speed", frames, rank="grad")
    assert (by_grad["score"] == by_grad["grad"].abs()).all() and by_grad["score"].is_monotonic_decreasing
    top = by_grad.iloc[0]
    same = ranked.set_index(["layer", "neuron"]).loc[(top["layer"], top["neuron"])]
    assert same["sign"] == top["sign"] and same["grad"] == top["grad"]  # one pass, two orderings


def test_sae_latents_match_a_feature_add_steer(tiny_model, frames):
    """An SAE latent's gradient sum is the slope of a real add-feature edit (error term kept)."""
    from sae_lens.saes.topk_sae import TopKSAE, TopKSAEConfig

    from core.sae.intervene import SaeEdit

    torch.manual_seed(0)
    cfg = TopKSAEConfig(d_in=tiny_model.info.d_model, d_sae=32, k=4)
    cfg.metadata.hook_name = "vlm.L1.resid_post"
    sae = TopKSAE(cfg).eval()
    df = A.attribute(tiny_model, "speed", frames[:1], layers=[0], sae=sae)
    rows = df[df["kind"] == "sae"]
    assert len(rows) == 32 and rows["feature"].notna().all()
    r = rows.reindex(rows["grad"].abs().sort_values(ascending=False).index).iloc[0]
    obs, noise, h = frames[0], chunk_noise(tiny_model, 0), 0.1
    slope = 0
    for text in contrast_prompts(A.task_of(obs)):
        f = [metric_on(tiny_model, obs, text, noise,
                       [("vlm.L1.resid_post", SaeEdit(sae, e, features=[int(r["feature"])]))]) for e in (h, -h)]
        slope += (f[0] - f[1]) / (2 * h) / 2
    assert abs(r["grad"]) > 1e-4 and abs(slope - r["grad"]) < 3e-6 + 1e-2 * abs(slope)  # as for neurons


def test_patching_check_reports_correlations(tiny_model, frames, ranked):
    """Each top neuron's estimate against its real patch, one by one (a Pearson over 4 top + 4 random
    neurons would pass a wrong scale or most wrong estimates: the top ones dominate it), and one patch
    redone here with the test's own hook."""
    check = P.patching_check(tiny_model, "speed", frames[:1], P.check_sample(ranked, 8))
    assert check["n_neurons"] == 8 and check["n_frames"] == 1 and len(check["rows"]) == 8
    top = [r for r in check["rows"] if r["top"]]
    assert len(top) == 4
    # The metric (~0.5) rounds at ~6e-8, so a patch's effect carries ~1.2e-7 of round-off; linearity measured
    # within 1 % on these neurons (effects ~1e-5).
    for r in top:
        assert abs(r["actual"]) > 5e-6 and abs(r["estimate"] - r["actual"]) < 2.5e-7 + 0.02 * abs(r["actual"]), r
    assert check["top_only"]["pearson"] > 0.99
    r, obs = top[0], frames[0]
    pos, neg = contrast_prompts(A.task_of(obs))
    noise, name = chunk_noise(tiny_model, 0), f"vlm.L{r['layer']}.mlp.act"
    a_pos = A.prefix_acts(tiny_model, A.with_task(obs, pos), [name])[0][name][:, r["neuron"]]
    patched = metric_on(tiny_model, obs, neg, noise, [(name, set_neuron(r["neuron"], a_pos))])
    assert patched - metric_on(tiny_model, obs, neg, noise) == pytest.approx(r["actual"], abs=1e-9)


def run(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_json_and_table(capsys, tmp_path, tiny_smolvla_dir):
    out_file = tmp_path / "attr.json"
    code, out, _ = run(capsys, "attribute", "--model", str(tiny_smolvla_dir), "--synthetic", "--frames", "2",
                       "--metric", "gripper", "--check", "6", "--check-frames", "1", "--top", "5", "--json",
                       "--out", str(out_file))
    assert code == 0
    d = json.loads(out)
    assert len(d["rows"]) == 5 and d["meta"]["n_frames"] == 2 and d["meta"]["metric"] == "gripper"
    assert all({"kind", "layer", "neuron", "sign", "score", "act_diff", "sign_agree"} <= set(r) for r in d["rows"])
    assert [r["score"] for r in d["rows"]] == sorted((r["score"] for r in d["rows"]), reverse=True)
    assert {"pearson", "spearman", "n_neurons"} <= set(d["check"]) and d["check"]["n_neurons"] == 6
    full = json.loads(out_file.read_text())
    assert len(full["rows"]) == 3 * 128 and full["rows"][:5] == d["rows"]
    code, out, _ = run(capsys, "attribute", "--model", str(tiny_smolvla_dir), "--synthetic", "--frames", "1",
                       "--check", "0", "--top", "3", "--layers", "0-1")
    lines = out.strip().splitlines()
    assert code == 0 and lines[0].startswith("speed by attribution over 1 frames") and len(lines) == 6
    assert all(line.split()[1].startswith(("L0:", "L1:")) for line in lines[2:5])


@pytest.mark.parametrize("argv,msg", [
    (["--metric", "fast"], "metric 'fast': expected one of gripper, speed, vertical or toward:OBJ"),
    (["--metric", "toward:milk"], "metric toward:milk needs frames from the simulator (rollout frames or the dashboard's); "
                                  "recorded dataset and synthetic frames hold no object positions"),
    (["--layers", "3"], "layers [3]: out of range: steerable VLM layers are 0..2"),
    (["--layers", "0-x"], "layers '0-x': expected A-B or a comma list of ints"),
    (["--frames", "0"], "--frames 0: expected an int >= 1"),
])
def test_cli_bad_input_is_one_line(capsys, tiny_smolvla_dir, argv, msg):
    code, out, err = run(capsys, "attribute", "--model", str(tiny_smolvla_dir), "--synthetic", *argv)
    # (the model's loading notes may precede it on stderr)
    assert code == 2 and out == "" and err.strip().splitlines()[-1] == f"vlalens attribute: error: {msg}"
    assert "Traceback" not in err
