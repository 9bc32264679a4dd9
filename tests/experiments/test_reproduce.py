"""`vlalens reproduce`'s verdicts on a tiny synthetic results dir (no sweep is run): a claim inside the
measured interval passes, one outside fails, the claims file is checked key by key."""

import math

import pytest

from core.experiments.reproduce import CLAIMS, _bench, check_table, load_claims
from core.experiments.store import ResultStore

INSTR = "pick it up"


def _rows(root):
    """baseline: 10 rollouts, open/closed 80/80 each → ratio 1; steered α=8: open/closed 120/40 → ratio 3,
    with a spread so the bootstrap interval has width."""
    store = ResultStore(root)
    for i in range(10):
        store.write(dict(rollout_id=f"b{i}", model="embedded", suite="libero_object", task=0, init=i, seed=0,
                         instruction=INSTR, spec="none", alpha=None, condition="baseline", steps=160,
                         success=i < 7, open_steps=80, closed_steps=80, mean_disp=0.004 + 0.0002 * i))
        o = 110 + 2 * i
        store.write(dict(rollout_id=f"s{i}", model="embedded", suite="libero_object", task=0, init=i, seed=0,
                         instruction=INSTR, spec="sae:L16:v=open_close@8", alpha=8.0, condition="sae",
                         steps=160, success=False, open_steps=o, closed_steps=160 - o, mean_disp=0.008 + 0.0004 * i))
    store.write(dict(rollout_id="bad", model="embedded", suite="libero_object", task=0, init=0, seed=1,
                     instruction=INSTR, spec="sae:L16:v=open_close@8", alpha=8.0, condition="sae",
                     error="ValueError: boom"))  # failed rollouts never enter a cell
    return store.rollouts()


def test_claims_inside_pass_and_outside_fail(tmp_path):
    df = _rows(tmp_path)
    table = {"metric": "open_ratio", "cells": [
        {"cell": "base", "claimed": 1.0},                                  # exactly the measured value
        {"cell": "α=8 ok", "condition": "sae", "alpha": 8, "claimed": 3.2},
        {"cell": "α=8 README-like", "condition": "sae", "alpha": 8, "claimed": 2.0},  # outside the CI
        {"cell": "success", "metric": "success", "claimed": 0.7},
        {"cell": "speed ratio", "metric": "ratio:mean_disp", "condition": "sae", "alpha": 8,
         "over": {"condition": "baseline"}, "claimed": 10.0},
    ]}
    checks = {c.cell: c for c in check_table(df, "t", table, n_boot=500)}
    base, ok, out, succ, ratio = (checks[k] for k in ("base", "α=8 ok", "α=8 README-like", "success", "speed ratio"))
    assert base.n == 10 and base.measured == 1.0 and base.ok is True
    o = sum(110 + 2 * i for i in range(10))
    assert ok.n == 10 and ok.measured == pytest.approx(o / (1600 - o))  # the failed rollout is not counted
    assert ok.lo < 3.2 < ok.hi and ok.ok is True
    assert out.ok is False and out.lo > 2.0
    assert succ.measured == 0.7 and succ.ok is True and succ.how.startswith("Wilson")
    assert ratio.measured == pytest.approx(0.0098 / 0.0049) and ratio.ok is False
    assert "OUTSIDE" in out.line() and "ok" in ok.line()


def test_table_without_claims_is_measured_only(tmp_path):
    checks = check_table(_rows(tmp_path), "t", {"metric": "mean:mean_disp", "cells": []}, n_boot=200)
    assert sorted(c.cell for c in checks) == ["baseline", "sae α=8"]
    assert all(c.ok is None and c.claimed is None and c.lo <= c.measured <= c.hi for c in checks)


def test_benchmark_cell_is_checked_against_its_target(tmp_path):
    script = tmp_path / "bench.py"
    script.write_text("print('speed-up 2 vs 1 workers: 1.55x')\n")
    cell = {"cell": "speed-up", "command": str(script), "pattern": r"speed-up 2 vs 1 workers: ([0-9.]+)x",
            "claimed": 1.82}
    assert _bench("b", {**cell, "target": ">= 1.7"}).ok is False
    c = _bench("b", {**cell, "target": ">= 1.5"})
    assert c.ok is True and c.measured == 1.55 and math.isnan(c.lo)


def test_claims_file_is_checked(tmp_path):
    tables = load_claims(CLAIMS)  # the shipped file parses, with the README's tables
    assert {"fig3", "embedded", "speed_study", "benchmarks"} <= set(tables)
    assert len(tables["fig3"]["cells"]) == 6
    bad = tmp_path / "claims.yaml"
    bad.write_text("tables:\n  fig3:\n    sweep: x.yaml\n    cells:\n      - {cell: a, claimd: 1}\n")
    with pytest.raises(ValueError, match="fig3.cells\\[0\\]: unknown key 'claimd'"):
        load_claims(bad)


def test_cli_rejects_an_unknown_table(tmp_path, capsys):
    from core.cli import main

    assert main(["reproduce", "--only", "fig9", "--out", str(tmp_path)]) == 2
    assert "no such table" in capsys.readouterr().err and not any(tmp_path.iterdir())


def test_quick_sweep_is_a_subset_of_the_full_one(tmp_path):
    from core.experiments.reproduce import _quick_sweep
    from core.experiments.sweep import load_sweep
    from core.paths import REPO

    table = {"sweep": "assets/sweeps/embedded_eval.yaml", "inits": 2}
    quick = {j.rollout_id: j for j in load_sweep(_quick_sweep(table, tmp_path))}
    full = {j.rollout_id for j in load_sweep(REPO / table["sweep"])}
    assert len(quick) == 5 * 2 and set(quick) <= full  # same ids: a quick rerun can resume into a full one
    assert {j.init for j in quick.values()} == {0, 1}
