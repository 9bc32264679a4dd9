"""assets/claims.yaml holds one measured value per quantity, each with the interval it was measured with,
and `vlalens reproduce` fails only on a claim the project says it meets."""

from __future__ import annotations

import math

from core.experiments.reproduce import _bench, load_claims


def test_every_sweep_claim_has_its_interval_and_lies_inside_it():
    for name, t in load_claims().items():
        for c in t["cells"]:
            if "command" in c:
                continue
            assert "ci" in c and "n" in c, f"{name}/{c['cell']}: no measured interval"
            lo, hi = c["ci"]
            assert lo <= float(c["claimed"]) <= hi, f"{name}/{c['cell']}: claimed {c['claimed']} outside its own {c['ci']}"


def test_one_value_per_cell():
    """A cell measured in two tables (the vector's cells of Fig. 3 and Fig. 3 lite are the same rollouts) has
    the same value and interval in both."""
    tables = load_claims()
    seen: dict[tuple, tuple] = {}
    for name in ("fig3", "fig3_lite"):
        for c in tables[name]["cells"]:
            key = (c.get("condition", "baseline"), c.get("alpha"), c.get("metric", "open_ratio"), str(c.get("over")))
            val = (c["claimed"], tuple(c["ci"]))
            assert seen.setdefault(key, val) == val, f"{name}/{c['cell']}: {val} vs {seen[key]}"


def test_benchmark_claims_meet_their_target_or_are_recorded_missed():
    import operator
    import re

    ops = {">=": operator.ge, "<=": operator.le, ">": operator.gt, "<": operator.lt}
    for c in load_claims()["benchmarks"]["cells"]:
        if "claimed" not in c:
            continue
        op, bound = re.fullmatch(r"(>=|<=|>|<)\s*(-?[0-9.]+)", c["target"]).groups()
        met = ops[op](float(c["claimed"]), float(bound))
        assert met != bool(c.get("missed")), f"{c['cell']}: claimed {c['claimed']} vs target {c['target']}: " + (
            "met, yet recorded as missed" if met else "missed, and not recorded as missed")


def test_a_known_miss_is_reported_not_failed(tmp_path):
    script = tmp_path / "bench.py"
    script.write_text("print('speed-up 2 vs 1 workers: 1.55x')\n")
    cell = {"cell": "speed-up", "command": str(script), "pattern": r"speed-up 2 vs 1 workers: ([0-9.]+)x",
            "target": ">= 1.7"}
    plain = _bench("b", cell)
    assert plain.ok is False and plain.failed and "OUTSIDE" in plain.line()
    known = _bench("b", {**cell, "missed": "1.65 on a loaded box"})
    assert known.ok is False and not known.failed and "missed (known)" in known.line()
    met = _bench("b", {**cell, "target": ">= 1.5", "missed": "was 1.4"})
    assert met.ok is True and not met.failed and math.isnan(met.lo)


def test_reproduce_exits_0_on_a_known_miss_and_1_on_a_new_one(tmp_path, capsys):
    from core.cli import main

    script = tmp_path / "bench.py"
    script.write_text("print('ratio 0.79')\n")
    cell = "{cell: browser, command: '%s', pattern: 'ratio ([0-9.]+)', claimed: 0.79, target: '>= 0.9'%s}"
    for missed, rc in ((", missed: 'measured 0.79'", 0), ("", 1)):
        claims = tmp_path / f"claims{rc}.yaml"
        claims.write_text("tables:\n  benchmarks:\n    cells:\n      - " + cell % (script, missed) + "\n")
        assert main(["reproduce", "--claims", str(claims), "--out", str(tmp_path / "runs")]) == rc
        out = capsys.readouterr().out
        if rc == 0:
            assert "missed (known)" in out and "target still missed (known): benchmarks/browser: 0.79" in out
        else:
            assert "1 outside their measured interval or target: benchmarks/browser" in out


def test_d_and_ratio_cells_measure_what_the_report_prints(tmp_path):
    """A claims cell `d:mean_disp` / `open_ratio` with `over:` is exactly the report's d and ÷ random."""
    from core.experiments.report import summarize
    from core.experiments.reproduce import measure
    from core.experiments.store import ResultStore

    store = ResultStore(tmp_path)
    for cond, spec, alpha in (("baseline", "none", None), ("open", "clamp:L21:282@8", 8.0),
                              ("random_open", "random:L21@8#0", 8.0)):
        for i in range(8):
            o = 70 + 7 * i + (25 if cond == "open" else 0)
            store.write(dict(rollout_id=f"{cond}{i}", model="embedded", suite="libero_object", task=0, init=i, seed=0,
                             instruction="x", spec=spec, alpha=alpha, condition=cond, steps=160, success=True,
                             open_steps=o, closed_steps=160 - o, mean_disp=0.005 + 0.0004 * i * (cond != "open"),
                             max_height=0.3, draw=i if cond == "random_open" else None))
    df = store.rollouts()
    row = summarize(df, n_boot=300).set_index("label").loc["open α=8"]
    d = measure(df, {"condition": "open", "alpha": 8, "over": {"condition": "baseline"}}, "d:mean_disp", n_boot=300)
    assert d[:3] == (row.d_spd_base, row.d_spd_base_lo, row.d_spd_base_hi)
    r = measure(df, {"condition": "open", "alpha": 8, "over": {"condition": "random_open", "alpha": 8}}, "open_ratio",
                n_boot=300)
    assert r[:3] == (row.ratio_vs_rand, row.ratio_vs_rand_lo, row.ratio_vs_rand_hi) and row.control == "random_open"
