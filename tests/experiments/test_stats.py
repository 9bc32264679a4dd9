"""Statistics and metrics on data whose answers are known by hand."""

import math

import numpy as np
import pytest

from core.experiments.rollout import rollout_metrics
from core.experiments.stats import (bootstrap_ci, cohens_d, d_with_ci, mean_sd, pooled_ratio, ratio_of_ratios_with_ci,
                                    ratio_with_ci, wilson)


def test_cohens_d_pooled_sd():
    a, b = [1.0, 2.0, 3.0], [3.0, 4.0, 5.0]  # both sd 1 → pooled 1, means differ by 2
    assert cohens_d(a, b) == pytest.approx(-2.0)
    # unequal sizes: checked against the pooled-sd formula written out
    a, b = np.array([0.0, 1.0, 2.0]), np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    pooled = math.sqrt((2 * a.var(ddof=1) + 4 * b.var(ddof=1)) / 6)
    assert cohens_d(a, b) == pytest.approx((1.0 - 2.0) / pooled)
    assert math.isnan(cohens_d([1.0], [1.0, 2.0]))  # too few values
    assert cohens_d([1.0, 1.0], [0.0, 0.0]) == math.inf  # zero spread, different means
    assert cohens_d([1.0, 2.0, np.nan], [3.0, 4.0]) == pytest.approx(cohens_d([1.0, 2.0], [3.0, 4.0]))  # NaN dropped


def test_wilson_known_values():
    lo, hi = wilson(0, 10)  # the classic 0/10 interval: [0, 0.2775]
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    assert all(math.isnan(v) for v in wilson(0, 0))
    with pytest.raises(ValueError, match="k <= n"):
        wilson(3, 2)


def test_wilson_is_the_score_formula_and_the_bootstrap_is_bca():
    """The Wilson figures equal the score formula written out (what this module computed by hand
    before scipy); the bootstrap is scipy's BCa interval, seeded."""
    from scipy.stats import bootstrap

    z = 1.959963984540054
    for n in (1, 3, 10, 37):
        for k in range(n + 1):
            p, denom = k / n, 1 + z * z / n
            centre, half = (p + z * z / (2 * n)) / denom, z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
            assert wilson(k, n) == pytest.approx((max(0.0, centre - half), min(1.0, centre + half)), abs=1e-12)
    x = np.random.default_rng(3).exponential(1.0, 10)  # skewed, n = 10: where BCa and percentile differ
    ref = bootstrap((x,), np.mean, n_resamples=500, method="BCa", rng=np.random.default_rng(4)).confidence_interval
    assert bootstrap_ci(np.mean, [x], n_boot=500, seed=4) == pytest.approx((ref.low, ref.high), rel=1e-12)


def test_bootstrap_seeded_and_covers():
    rng = np.random.default_rng(1)
    x = rng.normal(10.0, 1.0, 200)
    ci1 = bootstrap_ci(np.mean, [x], n_boot=500, seed=7)
    assert ci1 == bootstrap_ci(np.mean, [x], n_boot=500, seed=7)  # same seed, same interval
    assert ci1[0] < x.mean() < ci1[1] and ci1[1] - ci1[0] == pytest.approx(2 * 1.96 / math.sqrt(200), rel=0.3)
    d, lo, hi = d_with_ci(x + 1.0, x, n_boot=300, seed=0)  # shift of one sd: d ≈ 1
    assert d == pytest.approx(1.0, rel=0.1) and lo < d < hi
    assert mean_sd([1.0, 2.0, 3.0]) == (2.0, 1.0, 3)


def test_open_ratio_pooled():
    assert pooled_ratio([3, 1], [1, 3]) == 1.0
    assert pooled_ratio([2], [0]) == math.inf
    r, lo, hi = ratio_with_ci([3, 1, 2, 2], [1, 3, 2, 2], n_boot=200, seed=0)
    assert r == 1.0 and lo <= r <= hi
    # A condition's ratio against its control's: (3+3)/(1+1) = 3 over (1+2)/(3+3) = 0.5 -> 6.
    x, lo, hi = ratio_of_ratios_with_ci([3, 3], [1, 1], [1, 2], [3, 3], n_boot=200, seed=0)
    assert x == 6.0 and lo <= x <= hi
    assert math.isnan(ratio_of_ratios_with_ci([3], [1], [], [])[0])  # no control: no number
    assert math.isnan(ratio_of_ratios_with_ci([3], [1], [0], [2])[0])  # the control never opened: no ratio
    assert ratio_of_ratios_with_ci([3], [1], [1], [0])[0] == 0.0  # a finite ratio against a never-closed control


def test_metrics_known_trajectory():
    # 3-4-5 steps: each move is 0.05 m; heights 0.1 → 0.3; two open (<0) and one closed command.
    eef = np.array([[0, 0, 0.1], [0.03, 0.04, 0.1], [0.03, 0.04, 0.15], [0.03, 0.04, 0.30]])
    m = rollout_metrics(eef, np.array([-1.0, -0.2, 1.0]), success=False)
    assert m["mean_disp"] == pytest.approx((0.05 + 0.05 + 0.15) / 3)
    assert m["max_height"] == pytest.approx(0.30)
    assert (m["open_steps"], m["closed_steps"], m["open_ratio"], m["steps"]) == (2, 1, 2.0, 3)
    assert rollout_metrics(eef, np.array([-1.0, -1.0, -1.0]), True)["open_ratio"] == math.inf
    with pytest.raises(ValueError, match="N >= 1"):
        rollout_metrics(eef, np.array([1.0]), False)


def test_summarize_known_table():
    """The report's statistics on a hand-made results table: d vs baseline, vs the random control, Wilson."""
    import pandas as pd

    from core.experiments.report import summarize

    rows = []
    def add(cond, spec, alpha, disp, draw=None, control=None, success=False, error=None):
        rows.append(dict(rollout_id=f"r{len(rows)}", suite="libero_10", task=0, condition=cond, spec=spec, alpha=alpha,
                         draw=draw, control=control, success=success, mean_disp=disp, max_height=0.5, open_steps=3,
                         closed_steps=1, error=error))
    for x in (1.0, 2.0, 3.0):
        add("baseline", "none", np.nan, x, success=x == 3.0)
        add("fast", "clamp:L25:1187@5", 5.0, x + 2, control="rnd")
    for d, x in enumerate((0.0, 1.0, 2.0, 10.0)):
        add("rnd", f"random:L25@5#{d}", 5.0, x, draw=d)
    add("fast", "clamp:L25:1187@5", 5.0, np.nan, control="rnd", error="boom")
    s = summarize(pd.DataFrame(rows), n_boot=100).set_index("condition")
    assert list(s.index) == ["baseline", "fast", "rnd"]  # baseline first
    assert s.loc["fast", "d_spd_base"] == pytest.approx(2.0) and s.loc["fast", "failed"] == 1
    assert s.loc["fast", "n"] == 3 and s.loc["fast", "d_spd_rand"] == pytest.approx(cohens_d([3, 4, 5], [0, 1, 2, 10]))
    assert s.loc["fast", "spd_pct_of_draws"] == 75.0  # mean 4 beats 3 of the 4 draw means
    assert (s.loc["baseline", "success_k"], s.loc["baseline", "n"]) == (1, 3)
    assert s.loc["baseline", "success_hi"] == pytest.approx(wilson(1, 3)[1])
    assert s.loc["baseline", "open_ratio"] == 3.0 and math.isnan(s.loc["rnd", "d_spd_rand"])
    assert s.loc["fast", "ratio_vs_rand"] == 1.0 and math.isnan(s.loc["rnd", "ratio_vs_rand"])  # same 3:1 everywhere


def test_default_control_matches_the_steer_kind():
    """A cell without `control:` is compared with random draws of a kind that controls it: neurons with
    random:…, an SAE vector with random-vector:…, a prompt with none."""
    import pandas as pd

    from core.experiments.report import summarize

    rows = []
    def add(cond, spec, alpha, disp, draw=None):
        rows.append(dict(rollout_id=f"r{len(rows)}", suite="libero_object", task=0, condition=cond, spec=spec,
                         alpha=alpha, draw=draw, control=None, success=False, mean_disp=disp, max_height=0.5,
                         open_steps=2, closed_steps=1, error=None))
    for x in (1.0, 2.0, 3.0):
        add("neurons", "clamp:L25:1187@5", 5.0, x)
        add("vector", "sae:L16:v=open_close@5", 5.0, x + 1)
        add("prompt", 'prompt:"move fast, "', np.nan, x)
    for d, x in enumerate((0.0, 1.0, 2.0)):
        add("rnd_neurons", f"random:L25@5#{d}", 5.0, x, draw=d)
        add("rnd_vector", f"random-vector:L16:~open_close@5#{d}", 5.0, x + 10, draw=d)
    s = summarize(pd.DataFrame(rows), n_boot=50).set_index("condition")
    assert s.loc["neurons", "d_spd_rand"] == pytest.approx(cohens_d([1, 2, 3], [0, 1, 2]))
    assert s.loc["vector", "d_spd_rand"] == pytest.approx(cohens_d([2, 3, 4], [10, 11, 12]))
    assert math.isnan(s.loc["prompt", "d_spd_rand"]) and math.isnan(s.loc["rnd_vector", "d_spd_rand"])


def test_permutation_p_matches_the_exact_enumeration():
    """Two-sided p of the mean difference, checked against every one of the C(6, 3) = 20 relabellings."""
    import itertools

    from core.experiments.stats import permutation_p

    a, b = [1.0, 2.0, 9.0], [0.5, 0.4, 0.3]
    pooled, obs = a + b, np.mean(a) - np.mean(b)
    diffs = [np.mean([pooled[i] for i in s]) - np.mean([pooled[i] for i in range(6) if i not in s])
             for s in itertools.combinations(range(6), 3)]
    exact = np.mean([abs(d) >= abs(obs) - 1e-12 for d in diffs])
    assert permutation_p(a, b) == pytest.approx(exact)  # scipy enumerates when it can: exact, not sampled
    assert math.isnan(permutation_p([1.0], b)) and math.isnan(permutation_p([], b))


def test_report_shows_a_condition_against_each_of_its_controls(tmp_path):
    """A sweep whose direction lists two controls (isotropic, then residual-covariance random directions): the
    summary's d vs random is against the first alone, and the report's controls table has the direction
    against each, per α, with d as computed by hand. Rows go through the real results store."""
    import pandas as pd

    from core.experiments.report import build_report, summarize
    from core.experiments.store import ResultStore

    store = ResultStore(tmp_path)
    speeds = {"dir": [3.0, 4.0, 5.0], "iso": [0.0, 1.0, 2.0, 10.0], "resid": [2.0, 3.0, 4.0, 6.0]}
    specs = {"dir": "dir:L2:v=fast_slow@5[pos=text]", "iso": "random-dir:L2:~fast_slow@5#{d}[pos=text]",
             "resid": "random-dir:L2:~fast_slow@5#{d}[pos=text,cov=resid]"}
    for cond, xs in speeds.items():
        for i, x in enumerate(xs):
            draw = None if cond == "dir" else i
            store.write(dict(rollout_id=f"{cond}{i}", model="embedded", suite="libero_object", task=0, init=i, seed=0,
                             spec=specs[cond].format(d=i), alpha=5.0, condition=cond, draw=draw, success=x > 2,
                             control="iso" if cond == "dir" else None, mean_disp=x, max_height=0.3, open_steps=1,
                             closed_steps=1, steps=10, wall_s=1.0))
    (tmp_path / "sweep.yaml").write_text(
        "conditions:\n  - {name: dir, spec: 'dir:L2:v=fast_slow@5[pos=text]', control: [iso, resid]}\n"
        "  - {name: iso, spec: 'random-dir:L2:~fast_slow@5#0[pos=text]', draws: 4}\n"
        "  - {name: resid, spec: 'random-dir:L2:~fast_slow@5#0[pos=text,cov=resid]', draws: 4}\n")
    paths = build_report(tmp_path, n_boot=50)
    s = summarize(ResultStore(tmp_path).rollouts(), n_boot=50).set_index("condition")
    assert s.loc["dir", "d_spd_rand"] == pytest.approx(cohens_d(speeds["dir"], speeds["iso"]))
    a = pd.read_csv(paths["controls_csv"]).set_index("control")
    assert list(a.index) == ["iso", "resid"] and (a["condition"] == "dir").all() and (a["alpha"] == 5).all()
    for name in ("iso", "resid"):
        assert a.loc[name, "d_spd"] == pytest.approx(cohens_d(speeds["dir"], speeds[name]))
        assert a.loc[name, "n"] == 3 and a.loc[name, "n_control"] == 4
    assert (a.loc["resid", "success_k"], a.loc["resid", "success_k_control"]) == (3, 3)
    html = open(paths["html"]).read()
    assert "Against each of its controls" in html
    assert "<td>dir α=5</td><td>iso</td>" in html and "<td>dir α=5</td><td>resid</td>" in html


def test_report_counts_target_rollouts_out_of_reach(tmp_path):
    """A target: cell whose controller ended pinned at its bound in 2 of 3 rollouts: the flag goes through the
    results store and the report says "out of reach in 2/3" beside the tracking."""
    from core.experiments.report import build_report, summarize
    from core.experiments.store import ResultStore

    store = ResultStore(tmp_path)
    for i, far in enumerate((True, True, False)):
        store.write(dict(rollout_id=f"t{i}", model="embedded", suite="libero_object", task=0, init=i, seed=0,
                         spec="target:1.5(dir:L2:v=fast_slow@0[pos=text])[ref=5]", condition="fast", steps=100,
                         success=True, open_steps=1, closed_steps=1, mean_disp=0.006, max_height=0.3, wall_s=1.0,
                         target_speed=7.5, tracking_error=0.2, alpha_mean=15.0, out_of_reach=far))
    df = ResultStore(tmp_path).rollouts()
    assert df["out_of_reach"].tolist() == [True, True, False]
    assert summarize(df, n_boot=50).iloc[0]["out_of_reach"] == 2
    assert "out of reach in 2/3" in open(build_report(tmp_path, n_boot=50)["html"]).read()


def test_report_gives_a_twin_targets_chunk_error_without_a_fixed_speed(tmp_path):
    """A target: cell with the twin reference (no ref=, so no target_speed): the report gives its chunk
    tracking error and mean α, and no speed-vs-target ratio (the target moves chunk by chunk)."""
    import math

    from core.experiments.report import build_report, summarize
    from core.experiments.store import ResultStore

    store = ResultStore(tmp_path)
    for i, err in enumerate((0.1, 0.2)):
        store.write(dict(rollout_id=f"t{i}", model="embedded", suite="libero_object", task=0, init=i, seed=0,
                         spec="target:0.85(dir:L2:v=fast_slow@-5[pos=text])", condition="slow", steps=100,
                         success=True, open_steps=1, closed_steps=1, mean_disp=0.006, max_height=0.3, wall_s=1.0,
                         target_speed=None, tracking_error=err, alpha_mean=-4.0, out_of_reach=False))
    row = summarize(ResultStore(tmp_path).rollouts(), n_boot=50).iloc[0]
    assert row["tracking_error"] == pytest.approx(0.15) and math.isnan(row.get("speed_vs_target", math.nan))
    assert "chunk error 0.15, mean α -4.0" in open(build_report(tmp_path, n_boot=50)["html"]).read()


def test_report_gives_named_by_placed_with_wilson_intervals(tmp_path):
    """Which object each rollout's instruction named against which one ended in the basket, through the real
    results store: counts per cell, Wilson CIs, 'nothing' for an empty basket, the HTML table."""
    import pandas as pd

    from core.experiments.report import build_report
    from core.experiments.store import ResultStore

    store = ResultStore(tmp_path)
    outcomes = {"milk_1": ["milk_1"] * 7 + ["butter_1"] * 2 + [None], "butter_1": ["butter_1"] * 4 + [None],
                "cream_cheese_1": [None] * 3}  # named, never placed: its own cell is 0/3, not missing
    i = 0
    for named, placed in outcomes.items():
        for p in placed:
            store.write(dict(rollout_id=f"r{i}", model="embedded", suite="libero_object", task=0, init=i, seed=0,
                             spec="none", condition="baseline", success=p == named, named=named, placed=p,
                             mean_disp=0.01, max_height=0.3, open_steps=1, closed_steps=1, steps=10, wall_s=1.0))
            i += 1
    paths = build_report(tmp_path, n_boot=50)
    c = pd.read_csv(paths["objects_csv"]).set_index(["named", "placed"])
    assert (c.loc[("milk_1", "milk_1"), "k"], c.loc[("milk_1", "milk_1"), "n"]) == (7, 10)
    assert (c.loc[("milk_1", "nothing"), "k"], c.loc[("butter_1", "milk_1"), "k"]) == (1, 0)
    lo, hi = wilson(7, 10)
    assert (c.loc[("milk_1", "milk_1"), "lo"], c.loc[("milk_1", "milk_1"), "hi"]) == pytest.approx((lo, hi))
    assert c.groupby("named")["k"].sum().to_dict() == {"butter_1": 5, "cream_cheese_1": 3, "milk_1": 10}
    assert (c.loc[("cream_cheese_1", "cream_cheese_1"), "k"], c.loc[("cream_cheese_1", "cream_cheese_1"), "n"]) == (0, 3)
    assert c.loc[("milk_1", "cream_cheese_1"), "k"] == 0
    html = open(paths["html"]).read()
    assert "named × placed" in html and f"<b>7/10</b> [{lo:.2f}, {hi:.2f}]" in html
    assert "grasps_csv" not in paths  # no grasp measures in these rows: no table


def test_report_says_where_the_picks_went_wrong(tmp_path):
    """Placed, lifted and still lost (dropped), never lifted (missed), per named object, with the median close
    offsets of the placed and the missed rollouts, through the real results store."""
    import pandas as pd

    from core.experiments.report import build_report
    from core.experiments.store import ResultStore

    store = ResultStore(tmp_path)
    rows = [("milk_1", "milk_1", 0.20, 0.01), ("milk_1", "milk_1", 0.22, 0.02), ("milk_1", None, 0.10, 0.015),
            ("milk_1", None, 0.002, 0.04), ("milk_1", None, 0.0, 0.06), ("butter_1", None, 0.001, None)]
    for i, (named, placed, lift, offset) in enumerate(rows):
        store.write(dict(rollout_id=f"r{i}", model="embedded", suite="libero_object", task=0, init=i, seed=0,
                         spec="none", condition="baseline", success=placed == named, named=named, placed=placed,
                         object_lift=lift, close_offset=offset, mean_disp=0.01, max_height=0.3, open_steps=1,
                         closed_steps=1, steps=10, wall_s=1.0))
    paths = build_report(tmp_path, n_boot=50)
    g = pd.read_csv(paths["grasps_csv"]).set_index("named")
    assert g.loc["milk_1", ["n", "placed", "dropped", "missed"]].tolist() == [5, 2, 1, 2]
    assert g.loc["milk_1", "close_offset_placed_cm"] == pytest.approx(1.5)
    assert g.loc["milk_1", "close_offset_missed_cm"] == pytest.approx(5.0)
    assert g.loc["butter_1", ["placed", "dropped", "missed"]].tolist() == [0, 0, 1]  # never told to close
    assert np.isnan(g.loc["butter_1", "close_offset_missed_cm"])
    assert "Where the picks went wrong" in open(paths["html"]).read()
