"""`vlalens report DIR`: per-condition statistics of a sweep as HTML (plotly.js inline: the machine is
offline) plus CSV files next to it.

Tables follow seed B's Tables 1–3 (condition, avg displacement m/step mean ± sd, max height mean ± sd,
d_spd vs baseline, success k/n), with bootstrap 95 % CIs on every d, a Wilson interval on success, and
d vs the matched random-draw distribution (all rollouts of the condition's control — its `control:` key,
else the first condition with random draws of a kind that controls this one's: `random:` for neurons and
concepts, `random-vector:` for SAE vectors — at the same task and α), and for the open/closed ratio that
ratio ÷ the control's and ÷ the baseline's. A condition whose `control:` lists several controls (a sweep's
isotropic and residual-covariance random directions, say) also gets a table against each (against_controls).
The figure is seed A's Fig. 3: open/closed gripper-step ratio vs α. Failed rollouts are counted and listed,
never folded into the metrics.
"""

from __future__ import annotations

import html
import math
from pathlib import Path


import numpy as np

from core.experiments.report_html import (confusion_table, controls_table, grasp_table, ratio_figure, summary_table,
                                         tradeoff_figure)
from core.experiments.stats import (bootstrap_ci, d_with_ci, mean_sd, permutation_p, ratio_of_ratios_with_ci,
                                   ratio_with_ci, wilson)


def _baseline_name(df) -> str | None:
    names = df.loc[df["spec"] == "none", "condition"].unique().tolist()
    return "baseline" if "baseline" in names else (names[0] if names else None)


def _kinds(spec) -> tuple[set[str], set[str]]:
    """(kinds a spec's steers are, kinds its random draws control); unparsable specs (failed rows) -> empty."""
    from core.steering.spec import SpecError, parse_spec

    try:
        steers = parse_spec(spec)
    except SpecError:
        return set(), set()
    return {s.kind for s in steers}, {k for s in steers if s.drawable for k in s.control_for}


def _random_names(df) -> dict[str, set[str]]:
    """Conditions with random draws -> the steer kinds they are a control for, in table order."""
    out: dict[str, set[str]] = {}
    for cond, spec in df[["condition", "spec"]].drop_duplicates().itertuples(index=False):
        controls = _kinds(spec)[1]
        if controls:
            out.setdefault(cond, set()).update(controls)
    return out


def _default_control(randoms: dict[str, set[str]], spec) -> list[str]:
    kinds = _kinds(spec)[0]
    return next(([name] for name, ctl in randoms.items() if ctl & kinds), [])


def condition_order(df, base: str | None, plan: list[str] | None = None) -> list[str]:
    """The sweep file's condition order when known (df.attrs["conditions"]), baseline first."""
    seen = list(dict.fromkeys(df["condition"]))
    plan = [c for c in (plan or df.attrs.get("conditions") or sorted(seen)) if c in seen]
    order = plan + [c for c in seen if c not in plan]
    return ([base] if base in order else []) + [c for c in order if c != base]


def summarize(df, n_boot: int = 2000, seed: int = 0):
    """One row per (suite, task, condition, alpha) with every statistic; df = the results table."""
    import pandas as pd

    ok = df[df["error"].isna()]
    base = _baseline_name(df)
    order = condition_order(df, base)
    randoms = _random_names(df)
    rows = []
    for (suite, task), g in df.groupby(["suite", "task"], sort=True):
        gok = ok[(ok["suite"] == suite) & (ok["task"] == task)]
        b = gok[gok["condition"] == base] if base else gok.iloc[:0]
        cells = g[["condition", "alpha"]].drop_duplicates()
        cells = cells.assign(o=cells["condition"].map(order.index)).sort_values(["o", "alpha"], na_position="first")
        for cond, alpha in zip(cells["condition"], cells["alpha"]):
            same_alpha = (gok["alpha"] == alpha) if not pd.isna(alpha) else gok["alpha"].isna()
            c = gok[(gok["condition"] == cond) & same_alpha]
            all_c = g[(g["condition"] == cond) & ((g["alpha"] == alpha) if not pd.isna(alpha) else g["alpha"].isna())]
            ctrl_names = [x for x in all_c["control"].dropna().unique()] or _default_control(randoms, all_c["spec"].iloc[0])
            ctrl = gok[gok["condition"].isin(ctrl_names) & same_alpha] if cond not in randoms else gok.iloc[:0]
            k, n = int(c["success"].sum()), len(c)
            row = dict(suite=suite, task=int(task), condition=cond, alpha=alpha,
                       label=cond if pd.isna(alpha) else f"{cond} α={alpha:g}", n=n, failed=len(all_c) - n,
                       control="" if cond in randoms else ",".join(ctrl_names),
                       success_k=k, success_rate=k / n if n else math.nan)
            row["success_lo"], row["success_hi"] = wilson(k, n)
            for m in ("mean_disp", "max_height"):
                row[f"{m}_mean"], row[f"{m}_sd"], _ = mean_sd(c[m])
            row["mean_disp_lo"], row["mean_disp_hi"] = bootstrap_ci(np.mean, [c["mean_disp"]], n_boot=n_boot, seed=seed)
            row["open_ratio"], row["open_ratio_lo"], row["open_ratio_hi"] = ratio_with_ci(
                c["open_steps"], c["closed_steps"], n_boot=n_boot, seed=seed)
            for tag, ref in (("base", b if cond != base else b.iloc[:0]), ("rand", ctrl)):
                for m, short in (("mean_disp", "spd"), ("max_height", "ht")):
                    d = d_with_ci(c[m], ref[m], n_boot=n_boot, seed=seed) if len(ref) else (math.nan,) * 3
                    row[f"d_{short}_{tag}"], row[f"d_{short}_{tag}_lo"], row[f"d_{short}_{tag}_hi"] = d
                row[f"p_spd_{tag}"] = permutation_p(c["mean_disp"], ref["mean_disp"], seed=seed) if len(ref) else math.nan
                # Seed A's metric against the same reference: this cell's open/closed ratio ÷ the reference's.
                row[f"ratio_vs_{tag}"], row[f"ratio_vs_{tag}_lo"], row[f"ratio_vs_{tag}_hi"] = ratio_of_ratios_with_ci(
                    c["open_steps"], c["closed_steps"], ref["open_steps"], ref["closed_steps"], n_boot=n_boot, seed=seed)
            if len(ctrl) and "draw" in ctrl and ctrl["draw"].notna().any() and n:
                # Where the condition's mean speed falls among the per-draw means of its random control.
                draws = ctrl.groupby("draw")["mean_disp"].mean().to_numpy()
                row["spd_pct_of_draws"] = float((draws < c["mean_disp"].mean()).mean() * 100)
                row["n_draws"] = len(draws)
            row.update(_tracking(c))
            rows.append(row)
    return pd.DataFrame(rows)


def against_controls(df, controls: dict[str, list[str]], n_boot: int = 2000, seed: int = 0):
    """One row per (suite, task, condition, alpha, control) for each condition with more than one control
    (`controls`: {condition: its controls, as the sweep file lists them}): its speed against that control's
    rollouts at the same α (all draws) — Cohen's d with its bootstrap CI and the permutation p — and both
    success counts."""
    import pandas as pd

    cols = ["suite", "task", "condition", "alpha", "control", "n", "n_control", "mean_disp", "mean_disp_control",
            "d_spd", "d_spd_lo", "d_spd_hi", "p_spd", "success_k", "success_k_control"]
    ok = df[df["error"].isna()]
    rows = []
    for cond, names in controls.items():
        if len(names) < 2:
            continue
        for (suite, task, alpha), c in ok[ok["condition"] == cond].groupby(["suite", "task", "alpha"], dropna=False):
            same = ok[(ok["suite"] == suite) & (ok["task"] == task)]
            same = same[same["alpha"].isna()] if pd.isna(alpha) else same[same["alpha"] == alpha]
            for name in names:
                ref = same[same["condition"] == name]
                d = d_with_ci(c["mean_disp"], ref["mean_disp"], n_boot=n_boot, seed=seed) if len(ref) else (math.nan,) * 3
                rows.append(dict(suite=suite, task=int(task), condition=cond, alpha=alpha, control=name, n=len(c),
                                 n_control=len(ref), mean_disp=float(c["mean_disp"].mean()),
                                 mean_disp_control=float(ref["mean_disp"].mean()) if len(ref) else math.nan,
                                 d_spd=d[0], d_spd_lo=d[1], d_spd_hi=d[2],
                                 p_spd=permutation_p(c["mean_disp"], ref["mean_disp"], seed=seed) if len(ref) else math.nan,
                                 success_k=int(c["success"].sum()), success_k_control=int(ref["success"].sum())))
    return pd.DataFrame(rows, columns=cols)


def object_confusion(df):
    """Which object the instruction named × which one ended in the receptacle: one row per (suite, task,
    condition, alpha, named, placed) with k of the n rollouts naming that object, and k/n's Wilson 95 % CI.
    `placed` "nothing" when no object ended inside; `named` "none" when the instruction named no scene object.
    Empty when the results predate these columns."""
    import pandas as pd

    ok = df[df["error"].isna()] if "named" in df else df.iloc[:0]
    if not len(ok) or ok["named"].isna().all() and ok["placed"].isna().all():
        return pd.DataFrame()
    ok = ok.assign(named=ok["named"].fillna("none"), placed=ok["placed"].fillna("nothing"))
    # Every named object is also a placed column, so its own cell is there (0/n) when it was never placed.
    objects = sorted((set(ok["placed"]) | set(ok["named"])) - {"nothing", "none"})
    rows = []
    for cell, ga in _named_cells(ok):
        n = len(ga)
        counts = ga["placed"].value_counts()
        for placed in ["nothing", *objects]:
            k = int(counts.get(placed, 0))
            lo, hi = wilson(k, n)
            rows.append(dict(**cell, placed=placed, k=k, n=n, rate=k / n, lo=lo, hi=hi))
    return pd.DataFrame(rows)


def _named_cells(ok):
    """(suite, task, condition, α, named) cells of the rows `ok`, each as its key fields and its rows; α NaN
    where the condition has none."""
    for (suite, task, cond, named), g in ok.groupby(["suite", "task", "condition", "named"], sort=False):
        for alpha, ga in g.groupby(g["alpha"].fillna(-math.inf), sort=True):
            yield dict(suite=suite, task=int(task), condition=cond, alpha=math.nan if alpha == -math.inf else alpha,
                       named=named), ga


LIFTED = 0.03  # m: the named object rose this far, so the gripper held it (as core.analysis.probes' `grasped`)


def grasp_outcomes(df):
    """Where the picks went wrong: per (suite, task, condition, α, named object), of its n rollouts how many
    placed it (success), how many lifted it ≥ 3 cm and still failed (`dropped`: the grasp held, the carry or
    the release did not), and how many never lifted it (`missed`: the grasp failed); with the median
    `close_offset` and `close_height` (cm, gripper to object when first told to close) of the successes and
    of the misses. Empty when the results predate these columns or named no object."""
    import pandas as pd

    ok = df[df["error"].isna()] if "object_lift" in df else df.iloc[:0]
    ok = ok[ok["object_lift"].notna()]
    rows = []
    for cell, ga in _named_cells(ok):
        won = ga["success"].astype(bool)
        lifted = ga["object_lift"] >= LIFTED
        missed = ~won & ~lifted
        rows.append(dict(**cell, n=len(ga), placed=int(won.sum()), dropped=int((~won & lifted).sum()),
                         missed=int(missed.sum()),
                         **{f"{m}_{k}_cm": float(ga.loc[sel, m].median() * 100) if m in ga else math.nan
                            for m in ("close_offset", "close_height")
                            for k, sel in (("placed", won), ("missed", missed))}))
    return pd.DataFrame(rows)


def _tracking(c) -> dict:
    """For target: rollouts, the controller's mean per-chunk tracking error and α, how many ended out of reach,
    and, for a fixed ref=, how close the rollout's mean speed came to its target (ratio, and how many within
    ±10 %; a twin reference's target moves chunk by chunk: none); empty for every other cell."""
    if "tracking_error" not in c or not c["tracking_error"].notna().any():
        return {}
    t = c[c["tracking_error"].notna()]
    # Results written before the flag have no out_of_reach column: none counted.
    far = int(t["out_of_reach"].fillna(False).astype(bool).sum()) if "out_of_reach" in t else 0
    out = dict(tracking_error=float(t["tracking_error"].mean()), alpha_mean=float(t["alpha_mean"].mean()),
               out_of_reach=far)
    fixed = c[c["target_speed"].notna()] if "target_speed" in c else c.iloc[:0]  # as reproduce's within_target counts
    if len(fixed):
        r = fixed["mean_disp"].to_numpy(float) * 1000 / fixed["target_speed"].to_numpy(float)
        out.update(speed_vs_target=float(np.mean(r)), within_10pct=int((np.abs(r - 1) <= 0.10).sum()))
    return out


def provenance_summary(df) -> tuple[str, list[str]]:
    """One header line of what the results were computed with, and a warning per provenance field whose
    value differs between rows (such rows are not comparable bit for bit). Rows from before provenance
    was recorded count as unknown."""
    from core.experiments.provenance import FIELDS, short

    ok = df[df["error"].isna()] if "error" in df else df
    vals = {}
    for f in FIELDS:
        col = ok[f].fillna("").astype(str) if f in ok else None
        vals[f] = [] if col is None else sorted(set(col))
    warnings = []
    for f, vs in vals.items():
        if f in ("sae_sha256", "vector_sha256"):
            # Unsteered rows have no SAE: only the steered rows' hashes must agree.
            vs = [v for v in vs if v]
        if len(vs) > 1:
            cut = [(v[:12] if f.endswith("sha256") else v) or "unrecorded" for v in vs]
            warnings.append(f"rows in this results dir differ in {f}: {', '.join(cut)}")
    one = {f: next((v for v in vs if v), "") for f, vs in vals.items()}
    return short(one), warnings


def has_ratio_curve(s) -> bool:
    """Whether Fig. 3 has something to show: a steered cell with an α and a finite open/closed ratio (a sweep
    of only a baseline and prompts has no α axis)."""
    c = s[s["alpha"].notna()]["open_ratio"]
    return bool(len(c) and np.isfinite(c.to_numpy(dtype=float)).any())


def build_report(results_dir: str | Path, out: str | Path | None = None, n_boot: int = 2000, seed: int = 0) -> dict:
    """Write the HTML report and summary.csv / open_ratio.csv / failures.csv next to it; returns their paths,
    the provenance header line and a warning per provenance field that differs between rows."""
    from core.experiments.store import ResultStore

    results_dir = Path(results_dir)
    df = ResultStore(results_dir).rollouts()
    if df is None or not len(df):
        raise FileNotFoundError(f"no results in {str(results_dir)!r} (expected rollouts.parquet or parts/rollouts/)")
    out = Path(out) if out else results_dir / "report.html"
    out.parent.mkdir(parents=True, exist_ok=True)
    plan = results_dir / "sweep.yaml"
    controls = {}
    if plan.is_file():  # the sweep file copied in by run_sweep: its condition order and each condition's controls
        import yaml

        from core.experiments.sweep import control_list

        conds = [c for c in (yaml.safe_load(plan.read_text()) or {}).get("conditions", []) if isinstance(c, dict)]
        df.attrs["conditions"] = [c.get("name") for c in conds]
        controls = {c["name"]: control_list(c.get("control"), c["name"]) for c in conds if c.get("control")}
    s = summarize(df, n_boot=n_boot, seed=seed)
    against = against_controls(df, controls, n_boot=n_boot, seed=seed)
    base = _baseline_name(df)
    paths = {"html": out, "summary_csv": out.with_name(out.stem + "_summary.csv"),
             "ratio_csv": out.with_name(out.stem + "_open_ratio.csv"),
             "failures_csv": out.with_name(out.stem + "_failures.csv")}
    confusion = object_confusion(df)
    if len(confusion):
        paths["objects_csv"] = out.with_name(out.stem + "_objects.csv")
        confusion.to_csv(paths["objects_csv"], index=False)
    grasps = grasp_outcomes(df)
    if len(grasps):
        paths["grasps_csv"] = out.with_name(out.stem + "_grasps.csv")
        grasps.to_csv(paths["grasps_csv"], index=False)
    if len(against):
        paths["controls_csv"] = out.with_name(out.stem + "_controls.csv")
        against.to_csv(paths["controls_csv"], index=False)
    s.to_csv(paths["summary_csv"], index=False)
    s[["suite", "task", "condition", "alpha", "n", "success_k", "open_ratio", "open_ratio_lo", "open_ratio_hi",
       "ratio_vs_base", "ratio_vs_base_lo", "ratio_vs_base_hi", "ratio_vs_rand", "ratio_vs_rand_lo",
       "ratio_vs_rand_hi"]].to_csv(
        paths["ratio_csv"], index=False)
    fails = df[df["error"].notna()][["rollout_id", "suite", "task", "init", "seed", "condition", "spec", "error"]]
    fails.to_csv(paths["failures_csv"], index=False)

    ordered = s
    prov, mixed = provenance_summary(df)
    parts = [f"<h1>VLA Lens sweep report</h1><p>{len(df)} rollouts ({len(fails)} failed) from "
             f"<code>{html.escape(str(results_dir))}</code>; models: {html.escape(', '.join(df['model'].unique()))}; "
             f"code: {html.escape(', '.join(df['code_version'].dropna().unique()))}. Displacement = mean end-effector "
             f"distance per control step (m); d = Cohen's d with pooled sd; CIs: seeded BCa bootstrap "
             f"({n_boot} resamples) and Wilson for success; p = two-sided permutation test of the mean speeds.</p><p>Provenance: {html.escape(prov)}</p>"]
    parts += [f"<p><b>Warning:</b> {html.escape(w)}</p>" for w in mixed]
    for (suite, task), g in ordered.groupby(["suite", "task"], sort=False):
        parts.append(f"<h2>{html.escape(suite)} task {task}</h2>" + summary_table(g))
        a = against[(against["suite"] == suite) & (against["task"] == task)]
        if len(a):
            parts.append("<h3>Against each of its controls</h3>" + controls_table(a))
        c = confusion[(confusion["suite"] == suite) & (confusion["task"] == task)] if len(confusion) else confusion
        if len(c):
            parts.append("<h3>Which object: named × placed</h3><p>k/n of the rollouts whose instruction named "
                         "the row's object, with the Wilson 95 % CI; bold: the named object placed (success).</p>"
                         + confusion_table(c))
        gr = grasps[(grasps["suite"] == suite) & (grasps["task"] == task)] if len(grasps) else grasps
        if len(gr):
            parts.append("<h3>Where the picks went wrong</h3><p>Of the rollouts naming the row's object: placed it; "
                         f"lifted it ≥ {LIFTED * 100:.0f} cm and still failed (dropped); never lifted it (missed). "
                         "Close offset and height: the gripper's horizontal distance from the object and its height "
                         "above the object's origin when first told to close (median, cm).</p>" + grasp_table(gr))
    # A plot only where it has something to show; plotly.js goes inline once, with the first one.
    figs = [ratio_figure(s, base)] if has_ratio_curve(s) else []
    if s["mean_disp_mean"].notna().any() and base is not None and (s["condition"] != base).any():
        figs.append(tradeoff_figure(s, base))
    parts += [f.to_html(full_html=False, include_plotlyjs=i == 0) for i, f in enumerate(figs)]
    if len(fails):
        parts.append("<h2>Failed rollouts</h2><pre>" + html.escape(
            "\n".join(f"{r.condition} init={r.init} seed={r.seed}: {str(r.error).splitlines()[0]}"
                      for r in fails.itertuples())) + "</pre>")
    style = ("<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse;margin-bottom:1.5em}"
             "td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}td:first-child{text-align:left}</style>")
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(f"<!doctype html><html><head><meta charset='utf-8'><title>VLA Lens report</title>{style}</head>"
                   f"<body>{''.join(parts)}</body></html>", encoding="utf-8")
    tmp.replace(out)
    return {**{k: str(v) for k, v in paths.items()}, "provenance": prov, "warnings": mixed}
