"""The multiplier sweep's table as HTML for the dashboard. The sweep and the exports themselves are core
(core.experiments.compare / .export); this file only formats what they return."""

from __future__ import annotations

import html

from app.panels import format_metric

KEYS = ("mean_disp", "max_height", "open_ratio", "success")


def sweep_report_html(table: list[dict]) -> str:
    """One row per cell of `MultiplierSweep.table()`: the baseline, then each α multiplier, with the
    metrics and their deltas vs the baseline."""
    if not table:
        return ""
    head = "".join(f"<th>{k}</th><th>Δ</th>" for k in KEYS)
    body = []
    for r in table:
        m, d = r["metrics"], r["deltas"]
        label = "base" if r["multiplier"] is None else f"×{r['multiplier']:g}"
        cells = "".join(f"<td>{format_metric(m.get(k))}</td><td>{format_metric(d.get(k))}</td>" for k in KEYS)
        body.append(f"<tr><td>{label}</td><td style='max-width:140px;overflow:hidden'>"
                    f"{html.escape(r['spec'])}</td>{cells}</tr>")
    return (f"<div id='vlalens-sweep' style='font:11px monospace;overflow-x:auto'><b>sweep report</b>"
            f"<table><tr><th>α×</th><th>spec</th>{head}</tr>{''.join(body)}</table></div>")
