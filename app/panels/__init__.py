"""Dashboard panels, one per file. Each takes a viser GUI api (server.gui) and core objects; none holds
logic beyond formatting what core returns."""

from __future__ import annotations

import html

import numpy as np


def bars_html(rows: list[tuple[str, float]], color: str = "#3a7bd5", title: str = "", label_em: float = 7.0) -> str:
    """A compact horizontal bar list (label, value), bar length ∝ |value|: cheap to resend, unlike plotly.
    A grid with a shrinkable bar column: it fits any panel width, never clipping labels or scores."""
    top = max((abs(v) for _, v in rows), default=1.0) or 1.0
    out = ["<div style='font:11px monospace;width:100%;box-sizing:border-box'>"]
    if title:
        out.append(f"<div style='font-weight:bold;overflow-wrap:anywhere'>{html.escape(title)}</div>")
    for label, v in rows:
        pct = 100.0 * abs(v) / top
        out.append(f"<div style='display:grid;grid-template-columns:minmax(0,{label_em}em) minmax(0,1fr) auto;"
                   f"align-items:center;gap:4px'>"
                   f"<span style='overflow-wrap:anywhere;white-space:pre-wrap'>{html.escape(repr(label)[1:-1])}</span>"
                   f"<span><span style='display:block;height:9px;width:{pct:.0f}%;background:{color}'></span></span>"
                   f"<span>{v:+.2f}</span></div>")
    return "".join(out) + "</div>"


def format_metric(x) -> str:
    """A metric value for an HTML table cell: – for missing, 4 significant digits for floats."""
    if x is None:
        return "–"
    if isinstance(x, (bool, np.bool_)):
        return str(bool(x))
    if isinstance(x, (float, np.floating)):
        return f"{float(x):.4g}"
    return html.escape(str(x))
