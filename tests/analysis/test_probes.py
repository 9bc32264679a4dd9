"""Probes per layer (core/analysis/probes.py): planted signals found and shuffled ones not, folds by rollout,
the control task, and the features a real sweep records."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from core.analysis import probes as P


def _table(n_rollouts=16, n_chunks=10, d=24, seed=0, label=None):
    rng = np.random.default_rng(seed)
    rid = np.repeat([f"r{i}" for i in range(n_rollouts)], n_chunks)
    X = rng.normal(size=(len(rid), d)).astype(np.float32)
    labels = pd.DataFrame({"rollout_id": rid, "step": np.tile(np.arange(n_chunks) * 8, n_rollouts)})
    labels["gripper_closed"] = label(X, rid, rng) if label else X[:, 0] > 0
    return P.ProbeTable(labels, {"L3.text": X})


def test_a_probe_finds_a_planted_linear_signal_and_not_its_control():
    w = np.random.default_rng(1).normal(size=24)
    table = _table(label=lambda X, rid, rng: X @ w > 0)
    res = P.fit_probes(table, ["gripper_closed"], groups=("text",), folds=4)
    row = res.iloc[0]
    assert row["score"] > 0.85 and row["ci_low"] > 0.75
    assert row["control"] < 0.65 and row["selectivity"] > 0.25


def test_folds_never_split_a_rollout():
    """A label that is one random class per rollout and features that identify the rollout: a split by frame
    would score near 1 by memorising rollouts; split by rollout the probe is at chance."""
    rid = np.repeat(np.arange(12), 6)
    for train, test in P.rollout_folds(rid, 4):
        assert not set(rid[train]) & set(rid[test])

    def per_rollout(X, rid, rng):
        ids = sorted(set(rid))
        code = {r: rng.normal(size=X.shape[1]) * 3 for r in ids}
        X += np.stack([code[r] for r in rid]).astype(np.float32)  # the rollout's fingerprint
        cls = {r: bool(rng.integers(2)) for r in ids}
        return np.array([cls[r] for r in rid])

    table = _table(n_rollouts=20, label=per_rollout, seed=3)
    row = P.fit_probes(table, ["gripper_closed"], groups=("text",), folds=5).iloc[0]
    assert row["score"] < 0.75


def test_the_control_task_gives_every_rollout_another_rollouts_labels():
    rid = np.repeat(["a", "b", "c", "d"], [3, 5, 4, 4])
    y = np.array([f"{r}{i}" for r, n in zip("abcd", [3, 5, 4, 4]) for i in range(n)])
    ctl = P.control_labels(y, rid, seed=0)
    for r in "abcd":
        got = {v[0] for v in ctl[rid == r]}
        assert len(got) == 1 and got != {r}  # one other rollout's sequence, in its order
    with pytest.raises(ValueError, match="at least 2 rollouts"):
        P.control_labels(y[:3], rid[:3])


def test_chunk_labels_follow_the_grasp():
    steps = pd.DataFrame({"step": range(40), "gripper_cmd": [-1.0] * 12 + [1.0] * 18 + [-1.0] * 10,
                          "eef_x": 0.0, "eef_y": 0.0, "eef_z": np.linspace(0.3, 0.1, 40)})
    starts = [0, 8, 16, 24, 32]
    object_z = [0.05, 0.05, 0.05, 0.12, 0.06]  # lifted at 24, put down by 32
    lab = P.chunk_labels(steps, starts, object_z, [0.3, 0.26, 0.22, 0.18, 0.14], success=True, named="milk_1")
    assert list(lab["gripper_closed"]) == [False, False, True, True, False]
    assert list(lab["grasped"]) == [False, False, False, True, False]
    assert list(lab["phase"]) == ["approach", "approach", "grasp", "carry", "release"]
    assert lab["speed"][1] == pytest.approx(1000 * 0.2 / 39, rel=1e-6)
    assert set(lab["named"]) == {"milk_1"} and lab["success"].all() and lab["eef_z"][1] == 0.26


def test_bad_probe_input_is_one_clear_line():
    table = _table()
    with pytest.raises(ValueError, match="label 'colour': expected one of"):
        P.fit_probes(table, ["colour"])
    with pytest.raises(ValueError, match=r"layer 7: the features hold layers \[3\]"):
        P.fit_probes(table, ["gripper_closed"], layers=[7])


@pytest.mark.usefixtures("embedded_model")
def test_a_sweep_with_features_records_a_row_per_chunk(tmp_path):
    """The real policy and simulator: every chunk start leaves its residuals per group and its labels; the
    probe table lines them up with the rollout's steps, and a probe's axis saves as a steerable direction."""
    import torch

    from core.analysis.directions import load_direction
    from core.experiments.sweep import run_sweep

    sweep = tmp_path / "probe.yaml"
    sweep.write_text("name: probe_test\nmodel: embedded\nhorizon: 16\nseeds: [0]\nrecord_poses: false\n"
                     "tasks:\n  - {suite: libero_object, task: 0, inits: [40, 41]}\n"
                     "features: {layers: [0, 3], spread: 3}\nconditions:\n  - {name: baseline}\n")
    stats = run_sweep(sweep, tmp_path / "run", workers=0, progress=False)
    assert stats["done"] == 2 and stats["failed"] == 0
    from core.experiments.features import probe_table
    from core.experiments.store import ResultStore

    table = probe_table(tmp_path / "run")
    # One row per chunk: the spread's extra passes at the same step are not recorded as the policy's.
    assert table.layers == [0, 3] and len(table.labels) == 4  # 16 steps = 2 chunks of 8, 2 rollouts
    spread = table.labels["chunk_spread"]
    assert spread.notna().all() and (spread > 0).all() and (spread < 1).all()
    # The spread draws from a generator of its own: the rollout is the one a plain rollout gives.
    from core.experiments.rollout import SimParams, run_rollout
    from core.models import load_model

    from core.hashes import policy_sha256

    model = load_model("embedded")
    assert table.policies == (policy_sha256(model),)  # what a meter fitted on this table records
    plain = run_rollout(model, SimParams("libero_object", 0, 40, 0), steps=16, record_poses=False)
    steps = ResultStore(tmp_path / "run").steps()
    rid = table.labels.loc[table.labels["init"] == 40, "rollout_id"].iloc[0]
    swept = steps[steps["rollout_id"] == rid].sort_values("step")
    cols = [f"action_{i}" for i in range(7)]
    np.testing.assert_allclose(swept[cols].to_numpy(), plain.steps[cols].to_numpy(), atol=1e-5)
    assert list(table.labels["step"][:2]) == [0, 8] and set(table.labels["init"]) == {40, 41}
    for g in P.GROUPS:
        x = table.features[f"L3.{g}"]
        assert x.shape == (4, 576) and np.isfinite(x).all() and np.abs(x).sum(1).min() > 0
    assert not np.allclose(table.features["L3.text"], table.features["L3.image"])
    assert (table.labels["eef_z"] > 0).all() and (table.labels["speed"] > 0).all()
    table.labels["gripper_closed"] = table.labels["step"] > 0  # a two-class label to draw an axis from
    d = P.probe_direction(table, "gripper_closed", "text")
    from core.analysis.directions import save_direction

    back = load_direction(str(save_direction(d, tmp_path / "probe_dir.safetensors")))
    # Layer 0's text tokens are the same embedded words in every frame: no axis there, and none invented.
    assert back.layers == [3] and back.meta["constant_layers"] == [0] and back.positions == "text"
    assert torch.isfinite(back.vector(3)).all() and back.norm(3) > 0


def test_the_conformal_threshold_keeps_its_false_alarm_rate():
    """Exchangeable successes: the realised false-alarm rate averages within [eps - 1/(n+1), eps]."""
    from core.analysis.failure import conformal_threshold

    rng = np.random.default_rng(0)
    eps, n = 0.1, 39
    rates = []
    for _ in range(400):
        tau = conformal_threshold(rng.normal(size=n), eps)
        rates.append(np.mean(rng.normal(size=500) > tau))
    assert eps - 1 / (n + 1) - 0.01 <= np.mean(rates) <= eps + 0.01
    assert conformal_threshold([0.2, 0.5], 0.1) == float("inf")  # too few to promise 10 %: never alarm


def test_the_failure_meter_reads_a_planted_failure_signal():
    """Rollouts whose features drift along one axis as they head for failure: the meter finds them on unseen
    init states; features without that signal give a meter near chance."""
    from core.analysis.failure import fit_failure

    rng = np.random.default_rng(2)
    rows, X, axis = [], [], rng.normal(size=16)
    for init in range(8):
        for k in range(4):
            fail = (init + k) % 2 == 0
            for c in range(10):
                rows.append(dict(rollout_id=f"{init}-{k}", init=init, step=8 * c, steps=80, success=not fail,
                                 grasped=False, **{f"{w}_pos_{a}": rng.normal() for w in ("eef", "object", "goal")
                                                   for a in "xyz"}))
                X.append(rng.normal(size=16) + (0.5 * c * axis if fail else 0))
    labels = pd.DataFrame(rows)
    X = np.array(X, dtype=np.float32)
    found = fit_failure(P.ProbeTable(labels, {"L2.pooled": X}), eps=0.2, folds=4)["features"]
    assert found["roc_auc"] > 0.9 and found["n_init_states"] == 8
    blind = fit_failure(P.ProbeTable(labels, {"L2.pooled": rng.normal(size=X.shape).astype(np.float32)}), eps=0.2,
                        folds=4)["features"]
    assert blind["roc_auc"] < 0.8


@pytest.mark.parametrize("features, msg", [("{layers: [0], spread: 1}", r"features.spread: 1 is invalid: expected 0 \(none\) or a number of draws in \[2, 64\]"),
                                           ("{layers: [0], draws: 4}", r"features: .* is invalid: expected \{layers")])
def test_a_bad_features_key_is_one_clear_line(tmp_path, features, msg):
    from core.experiments.sweep import SweepError, load_sweep

    sweep = tmp_path / "bad.yaml"
    sweep.write_text("name: bad\nmodel: embedded\nhorizon: 16\nseeds: [0]\ntasks:\n  - {suite: libero_object, task: 0, inits: [40]}\n"
                     f"features: {features}\nconditions:\n  - {{name: baseline}}\n")
    with pytest.raises(SweepError, match=msg):
        load_sweep(sweep)
