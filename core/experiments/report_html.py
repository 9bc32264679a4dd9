"""The HTML of `vlalens report`: the per-condition table (seed B's Tables 1-3), the table against each
control, the named × placed confusion tables, and the two figures (seed A's Fig. 3; speed effect against
success). The statistics they print are core.experiments.report's."""

from __future__ import annotations

import html
import math


def confusion_table(c) -> str:
    """One table per condition × α: rows the named object, columns the placed one, cells k/n [CI]."""
    parts = []
    for (cond, alpha), g in c.groupby(["condition", c["alpha"].fillna(-math.inf)], sort=False):
        placed = list(dict.fromkeys(g["placed"]))
        label = cond if alpha == -math.inf else f"{cond} α={alpha:g}"
        head = "".join(f"<th>{html.escape(p)}</th>" for p in placed)
        body = []
        for named, gn in g.groupby("named", sort=True):
            cells = {r.placed: r for r in gn.itertuples()}
            tds = "".join(
                f"<td><b>{r.k}/{r.n}</b> [{r.lo:.2f}, {r.hi:.2f}]</td>" if r.placed == named and r.k
                else f"<td>{r.k}/{r.n} [{r.lo:.2f}, {r.hi:.2f}]</td>"
                for r in (cells[p] for p in placed))
            body.append(f"<tr><td>{html.escape(named)}</td>{tds}</tr>")
        parts.append(f"<h4>{html.escape(label)}</h4><table><tr><th>named ↓ / placed →</th>{head}</tr>"
                     f"{''.join(body)}</table>")
    return "".join(parts)


def grasp_table(g) -> str:
    """One row per condition × α × named object: n, placed, dropped, missed, the median close offsets."""
    head = "".join(f"<th>{h}</th>" for h in ("condition", "named", "n", "placed", "dropped", "missed",
                                             "close offset placed / missed (cm)", "close height placed / missed (cm)"))
    body = "".join(
        f"<tr><td>{html.escape(r.condition if math.isnan(r.alpha) else f'{r.condition} α={r.alpha:g}')}</td>"
        f"<td>{html.escape(r.named)}</td><td>{r.n}</td><td>{r.placed}</td><td>{r.dropped}</td><td>{r.missed}</td>"
        f"<td>{_fmt(r.close_offset_placed_cm, 1)} / {_fmt(r.close_offset_missed_cm, 1)}</td>"
        f"<td>{_fmt(r.close_height_placed_cm, 1)} / {_fmt(r.close_height_missed_cm, 1)}</td></tr>"
        for r in g.itertuples())
    return f"<table><tr>{head}</tr>{body}</table>"


def _fmt(x, digits=5) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def _d(row, key) -> str:
    d, lo, hi = row[key], row[f"{key}_lo"], row[f"{key}_hi"]
    if d is None or math.isnan(d):
        return "—"
    ci = "" if math.isnan(lo) else f" [{lo:+.2f}, {hi:+.2f}]"
    return f"{d:+.2f}{ci}"


def _p(row, key) -> str:
    p = row.get(key)
    return "" if p is None or math.isnan(p) else f" p={p:.3g}"


def _target(row) -> str:
    err = row.get("tracking_error")
    if err is None or math.isnan(err):
        return "—"
    far = int(row.get("out_of_reach", 0) or 0)
    x = row.get("speed_vs_target")
    speed = "" if x is None or math.isnan(x) else f"{x:.2f}× ({int(row['within_10pct'])}/{row.n}); "
    return (f"{speed}chunk error {err:.2f}, mean α {row['alpha_mean']:+.1f}"
            + (f"; out of reach in {far}/{row.n}" if far else ""))


def _pct(row) -> str:
    """Where the condition's mean speed ranks among its random control's per-draw means."""
    p = row.get("spd_pct_of_draws")
    return "" if p is None or math.isnan(p) else f" (above {p:.0f} % of {int(row['n_draws'])} draws)"


def _ratio(row, key, unit: str = "") -> str:
    """An open/closed-style ratio with its CI (`key`, `key_lo`, `key_hi`), "—" where there is none."""
    x, lo, hi = row.get(key, math.nan), row.get(f"{key}_lo", math.nan), row.get(f"{key}_hi", math.nan)
    if x is None or math.isnan(x):
        return "—"
    return f"{x:.2f}{unit}" + ("" if math.isnan(lo) else f" [{lo:.2f}, {hi:.2f}]")


def summary_table(s) -> str:
    head = ["Condition", "Avg Disp. (m/step) mean ± sd [95% CI]", "Max Ht. (m)", "d_spd vs base [95% CI]", "d_spd vs random",
            "d_ht vs base", "Succ. k/n [Wilson 95%]", "open/closed [95% CI]", "÷ random [95% CI]",
            "speed ÷ target (within ±10 %)", "failed"]
    out = ["<table><tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>"]
    for _, r in s.iterrows():
        succ = f"{r.success_k}/{r.n}" + ("" if r.n == 0 else f" [{r.success_lo:.2f}, {r.success_hi:.2f}]")
        spd_ci = "" if math.isnan(r.mean_disp_lo) else f" [{_fmt(r.mean_disp_lo)}, {_fmt(r.mean_disp_hi)}]"
        cells = [r.label, f"{_fmt(r.mean_disp_mean)} ± {_fmt(r.mean_disp_sd)}{spd_ci}",
                 f"{_fmt(r.max_height_mean, 3)} ± {_fmt(r.max_height_sd, 3)}", _d(r, "d_spd_base") + _p(r, "p_spd_base"),
                 _d(r, "d_spd_rand") + _p(r, "p_spd_rand") + _pct(r), _d(r, "d_ht_base"), succ, _ratio(r, "open_ratio"),
                 _ratio(r, "ratio_vs_rand", "×"), _target(r), str(r.failed)]
        out.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in cells) + "</tr>")
    return "\n".join(out + ["</table>"])


def controls_table(a) -> str:
    head = ["Condition", "against", "Avg Disp. (m/step)", "the control's", "d_spd vs the control [95% CI]",
            "Succ. k/n", "the control's"]
    out = ["<table><tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>"]
    for _, r in a.iterrows():
        label = r.condition if r.alpha != r.alpha else f"{r.condition} α={r.alpha:g}"
        cells = [label, r.control, _fmt(r.mean_disp), _fmt(r.mean_disp_control), _d(r, "d_spd") + _p(r, "p_spd"),
                 f"{r.success_k}/{r.n}", f"{r.success_k_control}/{r.n_control}"]
        out.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in cells) + "</tr>")
    return "\n".join(out + ["</table>"])


def ratio_figure(s, base_name):
    """Seed A, Fig. 3: open/closed gripper-step ratio vs α, one line per steered condition, baseline as a
    dashed level with its CI band."""
    import plotly.graph_objects as go

    fig = go.Figure()
    for (suite, task), g in s.groupby(["suite", "task"]):
        where = f"{suite}/{task}"
        base = g[g["condition"] == base_name]
        for cond, c in g[g["alpha"].notna()].groupby("condition", sort=False):
            c = c.sort_values("alpha")
            fig.add_trace(go.Scatter(x=c["alpha"], y=c["open_ratio"], mode="lines+markers", name=f"{cond} ({where})",
                                     error_y=dict(type="data", symmetric=False,
                                                  array=(c["open_ratio_hi"] - c["open_ratio"]).clip(lower=0),
                                                  arrayminus=(c["open_ratio"] - c["open_ratio_lo"]).clip(lower=0))))
        for _, b in base.iterrows():
            fig.add_hline(y=b["open_ratio"], line_dash="dash", annotation_text=f"{b['label']} ({where})")
    fig.update_layout(title="Gripper open/closed step ratio vs α (seed A, Fig. 3); error bars: bootstrap 95 % CI",
                      xaxis_title="α", yaxis_title="open steps / closed steps", template="plotly_white", height=480)
    return fig


def tradeoff_figure(s, base_name):
    """Speed effect against success: one line per steered condition through its α values (labelled),
    prompts and other α-free conditions as single points; error bars are the d CI and the Wilson interval.
    A steer that changes speed only by breaking the task sits low on this plot."""
    import plotly.graph_objects as go

    fig = go.Figure()
    for (suite, task), g in s.groupby(["suite", "task"]):
        for cond, c in g[g["condition"] != base_name].groupby("condition", sort=False):
            c = c.sort_values("alpha")
            labels = [f"α={a:g}" if a == a else cond for a in c["alpha"]]
            fig.add_trace(go.Scatter(
                x=c["d_spd_base"], y=c["success_rate"], mode="lines+markers+text", text=labels,
                textposition="top center", name=f"{cond} ({suite}/{task})",
                error_x=dict(type="data", symmetric=False, array=(c["d_spd_base_hi"] - c["d_spd_base"]).clip(lower=0),
                             arrayminus=(c["d_spd_base"] - c["d_spd_base_lo"]).clip(lower=0)),
                error_y=dict(type="data", symmetric=False, array=(c["success_hi"] - c["success_rate"]).clip(lower=0),
                             arrayminus=(c["success_rate"] - c["success_lo"]).clip(lower=0))))
        for _, b in g[g["condition"] == base_name].iterrows():
            fig.add_hline(y=b["success_rate"], line_dash="dash", annotation_text=f"{b['label']} success")
    fig.add_vline(x=0, line_dash="dot")
    fig.update_layout(title="Speed effect vs success across α (Cohen's d of mean eef displacement vs baseline; "
                            "error bars: bootstrap 95 % CI, Wilson 95 %)",
                      xaxis_title="d_spd vs baseline", yaxis_title="success rate", template="plotly_white", height=520)
    return fig
