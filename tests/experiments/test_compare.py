"""Compare and the α-multiplier sweep (core.experiments.compare, `vlalens compare`) with the real tiny
SmolVLA checkpoint in a real LIBERO env: few steps, one chunk of 4 actions per 4 steps."""

import json
from pathlib import Path

import numpy as np
import pytest

from core.experiments.compare import compare, metric_deltas, multiplier_sweep, read_pairs, scale_spec
from core.experiments.store import ResultStore

STEPS = 4  # the tiny model's chunk: one policy call per rollout


@pytest.fixture
def sim(tiny_sim):
    return tiny_sim


def test_alpha_zero_compare_has_zero_deltas_and_is_stored_as_a_pair(tiny_model, sim, tmp_path):
    c = compare(tiny_model, sim, "add:L1:3@0", init=1, seed=3, steps=STEPS, out=tmp_path)
    assert c.base.spec == "none" and c.steered.spec == "add:L1:3@0"
    assert c.steered.fired == {"vlm.L1.mlp.act": 1} and c.base.fired == {}  # the hook ran, and added nothing:
    assert c.deltas == {"mean_disp": 0.0, "max_height": 0.0, "open_ratio": 0.0, "success": 0.0, "steps": 0.0}
    rows = ResultStore(tmp_path).rollouts()
    assert sorted(rows["condition"]) == ["baseline", "steered"]
    assert set(rows["init"]) == {1} and set(rows["seed"]) == {3} and set(rows["spec"]) == {"none", "add:L1:3@0"}
    assert read_pairs(tmp_path) == [dict(baseline=c.ids[0], steered=c.ids[1], spec="add:L1:3@0", init=1, seed=3)]
    s = c.summary()
    json.dumps(s)  # JSON-ready as printed by the CLI
    assert s["baseline"]["steps"] == STEPS and s["deltas"] == c.deltas


def test_a_real_steer_changes_actions_and_deltas_are_steered_minus_baseline(tiny_model, sim):
    c = compare(tiny_model, sim, "clamp:L1:3,L1:5,L1:7@40", init=0, seed=1, steps=STEPS)
    a_base = c.base.steps[[f"action_{i}" for i in range(7)]].to_numpy()
    a_steer = c.steered.steps[[f"action_{i}" for i in range(7)]].to_numpy()
    assert np.abs(a_base - a_steer).max() > 1e-4  # same seed and init: only the steer differs
    for k in ("mean_disp", "max_height"):
        assert c.deltas[k] == pytest.approx(c.steered.metrics[k] - c.base.metrics[k])


def test_multiplier_sweep_goes_through_the_store_and_resumes(tiny_model, sim, tmp_path):
    res = multiplier_sweep(tiny_model, sim, "add:L1:3@4", [0, 1], init=2, seed=0, steps=STEPS, out=tmp_path)
    assert [r["spec"] for r in res.rows] == ["none", "add:L1:3@0", "add:L1:3@4"] and res.ran == 3
    table = res.table()
    assert [t["multiplier"] for t in table] == [None, 0.0, 1.0]
    assert table[1]["deltas"]["mean_disp"] == 0.0  # add α×0 is the unsteered model, bit for bit
    df = ResultStore(tmp_path).rollouts()
    assert len(df) == 3 and sorted(df["condition"]) == ["baseline", "multiplier", "multiplier"]
    again = multiplier_sweep(tiny_model, sim, "add:L1:3@4", [0, 1], init=2, seed=0, steps=STEPS, out=tmp_path)
    assert again.ran == 0 and [r["rollout_id"] for r in again.rows] == [r["rollout_id"] for r in res.rows]
    from core.experiments.report import build_report  # a multiplier sweep reads like any sweep

    import pandas as pd

    paths = build_report(tmp_path, n_boot=50)
    summary = pd.read_csv(paths["summary_csv"])
    assert set(summary["condition"]) == {"baseline", "multiplier"} and Path(paths["html"]).exists()


def test_scale_spec_and_bad_input(tiny_model, sim):
    assert scale_spec('clamp:L25:1187@5;prompt:"fast "', 2) == 'clamp:L25:1187@10;prompt:"fast "'
    assert scale_spec("sae:L16:v=open_close@4", -0.5) == "sae:L16:v=open_close@-2"
    assert metric_deltas({"open_ratio": float("inf")}, {"open_ratio": 2.0}, ["open_ratio"]) == {"open_ratio": None}
    with pytest.raises(ValueError, match="multiplier=nan"):
        scale_spec("add:L1:3@1", float("nan"))
    with pytest.raises(ValueError, match="spec='none'"):
        compare(tiny_model, sim, "none", steps=STEPS)
    with pytest.raises(ValueError, match="each multiplier may appear once"):
        multiplier_sweep(tiny_model, sim, "add:L1:3@1", [1, 1], steps=STEPS)


def test_cli_compare_prints_both_metric_sets_and_deltas(tiny_smolvla_dir, capsys, tmp_path):
    """`vlalens compare --steer SPEC --init K` end to end (its own model load and env: ~20 s)."""
    from core.cli import main

    rc = main(["compare", "--model", str(tiny_smolvla_dir), "--steer", "add:L1:3@0", "--init", "1", "--steps",
               str(STEPS), "--json", "--out", str(tmp_path)])
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["spec"] == "add:L1:3@0" and out["init"] == 1 and out["baseline"]["steps"] == STEPS
    assert set(out["steered"]) == set(out["baseline"]) == set(out["deltas"])
    assert out["deltas"]["mean_disp"] == 0.0
    assert len(read_pairs(tmp_path)) == 1
    assert main(["compare", "--steer", "clamp:L1:3@x"]) == 2  # a bad spec: one line, before any load
    assert "alpha 'x'" in capsys.readouterr().err
    assert main(["compare", "--steer", "sae:L16:F3@8[mode=set]", "--control-draws", "2"]) == 2
    assert "has no matched random control" in capsys.readouterr().err


def test_compare_with_matched_random_controls_feeds_the_report(tiny_model, sim, tmp_path):
    """control_draws: N rollouts of the matched random control beside the pair; the store's rows name
    the control, so `vlalens report` places the steered cell among the random draws."""
    from core.experiments.report import summarize

    c = compare(tiny_model, sim, "clamp:L1:3-,L2:5@40", init=0, seed=1, steps=STEPS, out=tmp_path, control_draws=3)
    assert c.control_specs == [f"random:L1-,L2@40#{d}" for d in range(3)]
    assert len(c.control_metrics) == 3
    rows = ResultStore(tmp_path).rollouts()
    ctrl = rows[rows["condition"] == "control"].sort_values("draw")
    steered = rows[rows["condition"] == "steered"].iloc[0]
    assert sorted(ctrl["draw"]) == [0, 1, 2] and steered["control"] == "control"
    assert ctrl["resolved"].nunique() == 3  # three different random pairs
    # The ranks recounted from the stored rows (the metrics the store wrote, not the Comparison's own lists).
    above = c.above_controls()
    for k in ("mean_disp", "max_height"):
        assert above[k] == int((ctrl[k] < steered[k]).sum()), k
    assert len(set(ctrl["mean_disp"])) == 3  # three distinct values: a rank among them is informative
    s = summarize(rows, n_boot=50).set_index("condition")
    # One steered rollout: no d (it needs two per group), but its rank among the draws.
    assert s.loc["steered", "n_draws"] == 3
    assert s.loc["steered", "spd_pct_of_draws"] == pytest.approx(100 * (ctrl["mean_disp"] < steered["mean_disp"]).mean())
    summary = c.summary()
    json.dumps(summary)
    assert [x["spec"] for x in summary["controls"]] == c.control_specs
    with pytest.raises(ValueError, match="no matched random control"):
        compare(tiny_model, sim, 'prompt:"go "', steps=STEPS, control_draws=1)  # before any rollout


def test_cli_multiplier_sweep_prints_one_row_per_multiplier(tiny_smolvla_dir, capsys, tmp_path):
    """`vlalens multiplier-sweep` end to end (its own model load and env)."""
    from core.cli import main

    assert main(["multiplier-sweep", "--model", str(tiny_smolvla_dir), "--steer", "add:L1:3@4", "--multipliers", "0,1",
                 "--steps", str(STEPS), "--json", "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert [r["multiplier"] for r in out["rows"]] == [None, 0.0, 1.0] and out["rows"][2]["spec"] == "add:L1:3@4"
    assert main(["multiplier-sweep", "--steer", "add:L1:3@4", "--multipliers", "a"]) == 2
    assert "--multipliers='a' is invalid" in capsys.readouterr().err
