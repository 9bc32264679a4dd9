"""assets/claims.yaml holds one measured value per quantity, each with the interval it was measured with,
`vlalens reproduce` fails only on a claim the project says it meets, and the README's findings (and the
results pages' "In short") quote only numbers of the claims tables of their page."""

from __future__ import annotations

import json
import math
import re

import pytest

from core.experiments.reproduce import _bench, load_claims
from core.paths import REPO


def test_every_sweep_claim_has_its_interval_and_lies_inside_it():
    for name, t in load_claims().items():
        for c in t["cells"]:
            if "command" in c or "data" in t:  # benchmarks: a target; recorded tables: their data file (below)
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


def test_within_target_cells_count_what_the_report_prints(tmp_path):
    """`within_target` is the report's "within ±10 %" of a target: cell, with a Wilson interval."""
    from core.experiments.report import _tracking
    from core.experiments.reproduce import measure
    from core.experiments.stats import wilson
    from core.experiments.store import ResultStore

    store = ResultStore(tmp_path)
    for i, disp in enumerate((0.0050, 0.0052, 0.0056, 0.0046, 0.0045, 0.0062)):  # target 5.1 mm/step
        store.write(dict(rollout_id=f"t{i}", model="embedded", suite="libero_object", task=0, init=i, seed=0,
                         instruction="x", spec="target:0.85(dir:L2:v=fast_slow@0[pos=text])[ref=6]", alpha=None,
                         condition="target_down", steps=400, success=True, open_steps=1, closed_steps=1,
                         mean_disp=disp, max_height=0.3, target_speed=5.1, tracking_error=0.3, alpha_mean=-5.0))
    df = store.rollouts()
    v, lo, hi, n, how = measure(df, {"condition": "target_down"}, "within_target")
    # |0.98-1|, |1.02-1|, |1.098-1|, |0.902-1| <= 0.10; 0.882 and 1.216 are not
    assert _tracking(df)["within_10pct"] == 4 and (v, n) == (4 / 6, 6) and (lo, hi) == wilson(4, 6)
    assert how == "Wilson 95 %"


def test_a_recorded_table_is_listed_not_rerun(tmp_path, capfd):
    from core.cli import main

    claims = tmp_path / "claims.yaml"
    claims.write_text("tables:\n  attribution:\n    title: t\n    data: docs/results/data/attribution_speed.json\n"
                      "    cells:\n      - {cell: pearson, claimed: 0.966}\n")
    assert main(["reproduce", "--claims", str(claims), "--out", str(tmp_path / "runs")]) == 0
    out = capfd.readouterr().out  # the tables go to the real stdout (sys.__stdout__)
    assert "not rerun" in out and "pearson" in out and "recorded" in out and "0 cells checked" in out
    claims.write_text("tables:\n  a:\n    sweep: x.yaml\n    data: y.json\n    cells: []\n")
    with pytest.raises(ValueError, match="'data' is the JSON file of a table that is not rerun"):
        load_claims(claims)


# ----- recorded tables (data:) against their data file ---------------------------------------------------

def _layers(rows, lo, hi, key):
    return [r[key] for r in rows if lo <= r["layer"] <= hi]


def _text_share(kinds, lo, hi):
    sel = [r for r in kinds if lo <= r["layer"] <= hi]
    return sum(abs(r["attribution"]) for r in sel if r["kind"] == "text") / sum(abs(r["attribution"]) for r in sel)


def _excess(d, test, baseline, method):
    """A saliency map's excess over random cells at one check (deletion or insertion) and baseline."""
    return d[test][baseline]["maps"][method]["excess"]


# How each recorded cell follows from its table's data file; a cell with no entry here must say in `note`
# where its figure comes from instead.
RECORDED = {
    ("attribution", "Pearson, estimate vs real patching, 50 neurons × 3 frames (AMD EPYC)"):
        lambda d: d["check"]["pearson"] if (d["check"]["n_neurons"], d["check"]["n_frames"]) == (50, 3) else None,
    ("attribution", "Σ|attribution| per layer, layers 0–6, lowest (AMD EPYC)"):
        lambda d: min(_layers(d["layers"], 0, 6, "abs_attribution")),
    ("attribution", "Σ|attribution| per layer, layers 0–6, highest (AMD EPYC)"):
        lambda d: max(_layers(d["layers"], 0, 6, "abs_attribution")),
    ("attribution", "Σ|attribution| per layer, layers 7–28, highest (AMD EPYC)"):
        lambda d: max(_layers(d["layers"], 7, 28, "abs_attribution")),
    ("tokens", "share of |attribution| on text tokens, inputs of layers 0–7 (what layers 0–6 write)"):
        lambda d: _text_share(d["kinds"], 0, 7),
    ("saliency", "occlusion, deletion, grey (its own baseline)"): lambda d: _excess(d, "deletion", "grey", "occlusion"),
    ("saliency", "occlusion, deletion, blur"): lambda d: _excess(d, "deletion", "blur", "occlusion"),
    ("density", "lexical density, layers 21–28, lowest"): lambda d: min(_layers(d, 21, 28, "lexical")),
    ("density", "lexical density, layers 21–28, highest"): lambda d: max(_layers(d, 21, 28, "lexical")),
    ("density", "lexical density, layer 29"): lambda d: _layers(d, 29, 29, "lexical")[0],
    ("density", "lexical null, layers 21–29, highest"): lambda d: max(_layers(d, 21, 29, "lexical_null")),
    ("density", "lexical density, layers 0–17, highest"): lambda d: max(_layers(d, 0, 17, "lexical")),
    ("density", "lexical null, layers 0–17, highest"): lambda d: max(_layers(d, 0, 17, "lexical_null")),
}


def _decimals(x) -> int:
    t = repr(float(x)) if not isinstance(x, int) else str(x)
    return len(t.split(".")[1]) if "." in t and not t.endswith(".0") else 0


def test_recorded_cells_are_their_data_files_figures():
    bad = []
    for name, t in load_claims().items():
        if "data" not in t:
            continue
        path = REPO / t["data"]
        assert path.is_file(), f"{name}: data file {t['data']} does not exist"
        d = json.loads(path.read_text())
        for c in t["cells"]:
            f = RECORDED.get((name, c["cell"]))
            if f is None:
                if not c.get("note"):
                    bad.append(f"{name}/{c['cell']}: not computable from {t['data']} and no note says where it is from")
                continue
            v, claimed = f(d), float(c["claimed"])
            if v is None or abs(v - claimed) > 0.5 * 10 ** -_decimals(c["claimed"]) + 1e-12:
                bad.append(f"{name}/{c['cell']}: claimed {c['claimed']}, {t['data']} gives {v}")
    assert not bad, "\n".join(bad)


# ----- the docs' headline numbers against the claims -----------------------------------------------------

# Numbers in prose: signed (U+2212 or ASCII minus, plus), thousands with commas, decimals, k/n counts.
NUM = re.compile(r"(?<![\w.,/])([−+-]?)(\d{1,3}(?:,\d{3})+|\d+(?:\.\d+)?)(?:/(\d+))?(?![\d/])")
# Not numbers: code spans, neuron and layer ids (L25:1187, L2), the two papers' names.
NOT_NUMBERS = re.compile(r"`[^`]*`|\bL\d+(?::\d+)?[+−-]?|\bseed [AB]\b|\bFig\. \d")


def _scales(metric: str, recorded: bool) -> tuple[int, ...]:
    """How the docs may quote a cell: mean_disp (m/step) in mm/step; a share in %, a height in cm; else as is."""
    if metric in ("mean:mean_disp", "diff:mean_disp"):
        return (1000,)
    if recorded or metric in ("success", "within_target", "diff:max_height"):
        return (1, 100)
    return (1,)


# README findings rows with no claims table yet, and why.
UNRECORDED: dict[str, str] = {}  # README rows whose numbers no claims table holds yet, with why


def _numbers(text: str) -> list[tuple[str, float, int | None, int]]:
    """(as written, signed value, n of a k/n count or None, decimals) of each number in the text."""
    out = []
    for m in NUM.finditer(NOT_NUMBERS.sub(" ", text)):
        sign, digits, n = m.groups()
        v = float(digits.replace(",", "")) * (-1 if sign in ("−", "-") else 1)
        out.append((m.group(0), v, None if n is None else int(n), len(digits.split(".")[1]) if "." in digits else 0))
    return out


def _allowed(tables: list[dict]) -> tuple[set[float], list[float], set[tuple[int, int]]]:
    """What a number quoting these tables may be: exact values (counts, α, n, the numbers in cell names, the
    claims at each scale), claims to round, and (k, n) counts of success / within-target cells."""
    exact, rounded, counts = {0.0, 1.0}, [], set()  # 0 and 1: "CI spans 0 / 1"
    for t in tables:
        for c in t["cells"]:
            exact.update(v for _, v, _, _ in _numbers(str(c["cell"])))
            if c.get("alpha") is not None:
                exact.add(float(c["alpha"]))
            if c.get("n"):
                exact.add(float(c["n"]))
            vals = [c["claimed"], *(c.get("ci") or [])] if "claimed" in c else []
            for v in vals:
                for s in _scales(c.get("metric", t.get("metric", "open_ratio")), "data" in t):
                    rounded.append(float(v) * s)
                    if float(v) * s == round(float(v) * s, 6) == int(round(float(v) * s)):
                        exact.add(float(round(float(v) * s)))
            if c.get("metric", t.get("metric")) in ("success", "within_target") and c.get("n") and "claimed" in c:
                k = round(float(c["claimed"]) * int(c["n"]))
                counts.add((k, int(c["n"])))
                exact.add(float(k))
    return exact, rounded, counts


def unmatched(text: str, tables: list[dict]) -> list[str]:
    """The numbers in `text` that are no figure of these claims tables."""
    exact, rounded, counts = _allowed(tables)
    bad = []
    for raw, v, n, dec in _numbers(text):
        if n is not None:
            ok = (int(v), n) in counts
        elif dec == 0:
            ok = any(abs(v - e) < 1e-9 for e in exact)
        else:
            ok = any(abs(v - r) <= 0.5 * 10 ** -dec + 1e-9 for r in rounded) or any(abs(v - e) < 1e-9 for e in exact)
        if not ok:
            bad.append(raw)
    return bad


def _tables_of(page: str) -> list[dict]:
    page = page.partition("#")[0]
    return [t for t in load_claims().values() if t.get("readme") == page]


def _findings() -> list[tuple[str, str, str]]:
    """(study, result, page) of each row of the README's "Main findings" table."""
    text = (REPO / "README.md").read_text()
    section = text.split("## Main findings", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
        if len(cells) != 3 or cells[0] in ("study", "---"):
            continue
        link = re.search(r"\]\(([^)]+)\)", cells[2])
        rows.append((cells[0], cells[1], link.group(1) if link else ""))
    return rows


def test_readme_findings_quote_their_claims_rows():
    rows = _findings()
    assert len(rows) >= 10 and all(page.startswith("docs/results/") for _, _, page in rows), rows
    bad = []
    for study, result, page in rows:
        tables = _tables_of(page)
        if study in UNRECORDED:
            continue
        if not tables:
            bad.append(f"{study!r}: no claims table has readme {page.partition('#')[0]!r}")
            continue
        miss = unmatched(result.replace("\\|", "|"), tables)
        if miss:
            bad.append(f"{study!r}: {', '.join(miss)} not in the claims of {page.partition('#')[0]}")
    assert not bad, "README findings quote numbers assets/claims.yaml does not hold:\n" + "\n".join(bad)
    assert set(UNRECORDED) <= {s for s, _, _ in rows}, "an UNRECORDED entry names no README row"


def test_results_pages_in_short_quote_their_claims():
    bad = []
    for page in sorted((REPO / "docs" / "results").glob("*.md")):
        rel = str(page.relative_to(REPO))
        m = re.search(r"^In short: (.*?)(?:\n\n|\Z)", page.read_text(), re.S | re.M)
        tables = _tables_of(rel)
        if m is None or not tables:
            continue
        miss = unmatched(m.group(1), tables)
        if miss:
            bad.append(f"{rel}: {', '.join(miss)}")
    assert not bad, "results pages' 'In short' quote numbers their claims tables do not hold:\n" + "\n".join(bad)


def test_a_drifted_number_fails():
    fig3 = _tables_of("docs/results/fig3.md")
    assert unmatched("3.38× [2.18, 5.93], baseline 0.90 at α = 16; 9/10", fig3) == ["9/10"]
    assert unmatched("3.39× [2.18, 5.93] at α = 17", fig3) == ["3.39", "17"]
    speed = _tables_of("docs/results/speed-study.md")
    assert unmatched("5.98 mm/step, d −0.58…+0.20, 8–10/10, 0/10", speed) == []
    assert unmatched("6.19 mm/step, d +0.58, 0.598", speed) == ["6.19", "+0.58", "0.598"]
