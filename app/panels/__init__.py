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


def stacked_html(rows: list[tuple[str, dict[str, float]]], colours: dict[str, str], title: str = "") -> str:
    """One stacked bar per row (label, {part: value}): segment length ∝ |value| (the longest row fills the
    column), a legend of the parts, and each row's signed total."""
    top = max((sum(abs(v) for v in parts.values()) for _, parts in rows), default=1.0) or 1.0
    out = ["<div style='font:11px monospace;width:100%;box-sizing:border-box'>"]
    if title:
        out.append(f"<div style='font-weight:bold;overflow-wrap:anywhere'>{html.escape(title)}</div>")
    out.append("<div>" + " ".join(f"<span style='color:{c}'>■</span> {html.escape(k)}" for k, c in colours.items())
               + "</div>")
    for label, parts in rows:
        segs = "".join(f"<span title='{html.escape(k)} {v:+.4f}' style='display:inline-block;height:9px;"
                       f"width:{100.0 * abs(v) / top:.1f}%;background:{colours.get(k, '#999')}'></span>"
                       for k, v in parts.items() if v)
        out.append(f"<div style='display:grid;grid-template-columns:3em minmax(0,1fr) auto;align-items:center;gap:4px'>"
                   f"<span>{html.escape(label)}</span><span style='white-space:nowrap;overflow:hidden'>{segs}</span>"
                   f"<span>{sum(parts.values()):+.3f}</span></div>")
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
