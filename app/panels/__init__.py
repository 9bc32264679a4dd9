"""Dashboard panels, one per file. Each takes a viser GUI api (server.gui) and core objects; none holds
logic beyond formatting what core returns."""

from __future__ import annotations

import html

import numpy as np


def bars_html(rows: list[tuple[str, float]], color: str = "#3a7bd5", width_px: int = 150, title: str = "") -> str:
    """A compact horizontal bar list (label, value), bar length ∝ |value|: cheap to resend, unlike plotly."""
    top = max((abs(v) for _, v in rows), default=1.0) or 1.0
    out = [f"<div style='font:12px monospace'><b>{html.escape(title)}</b>"] if title else ["<div style='font:12px monospace'>"]
    for label, v in rows:
        w = int(width_px * abs(v) / top)
        out.append(f"<div style='display:flex;align-items:center;gap:4px;white-space:pre'>"
                   f"<span style='width:90px;overflow:hidden'>{html.escape(repr(label)[1:-1])}</span>"
                   f"<span style='display:inline-block;height:10px;width:{w}px;background:{color}'></span>"
                   f"<span>{v:+.2f}</span></div>")
    return "".join(out) + "</div>"


def metric_delta(a, b):
    """a − b for two metric values, None when either is missing or not a number."""
    try:
        return float(a) - float(b)
    except (TypeError, ValueError):
        return None


def format_metric(x) -> str:
    """A metric value for an HTML table cell: – for missing, 4 significant digits for floats."""
    if x is None:
        return "–"
    if isinstance(x, (bool, np.bool_)):
        return str(bool(x))
    if isinstance(x, (float, np.floating)):
        return f"{float(x):.4g}"
    return html.escape(str(x))
