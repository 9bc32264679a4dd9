"""Export a dashboard rollout (parquet + JSON manifest with the exact spec + GIF) and format sweep reports."""

from __future__ import annotations

import html
import json
import time
from pathlib import Path

import numpy as np

from app.panels import format_metric, metric_delta


def export_rollout(ro, extras: dict, out_root: Path | str, model_name: str = "") -> Path:
    """Write steps.parquet, poses.parquet, manifest.json and (with frames) policy_view.gif; returns the dir."""
    out = Path(out_root) / (ro.rollout_id or time.strftime("rollout-%Y%m%d-%H%M%S"))
    out.mkdir(parents=True, exist_ok=True)
    ro.steps.to_parquet(out / "steps.parquet", index=False)
    if ro.poses is not None:
        ro.poses.to_parquet(out / "poses.parquet", index=False)
    history = extras.get("spec_history", [])
    manifest = dict(
        rollout_id=ro.rollout_id, model=model_name, **{**extras.get("sim", {}), "seed": extras.get("seed")},
        instruction=ro.instruction, base_instruction=extras.get("base_instruction"),
        spec=ro.spec, spec_history=[{"from_step": s, "spec": sp} for s, sp in history],
        spec_changed_mid_rollout=len(history) > 1, metrics=_jsonable(ro.metrics), stopped=ro.stopped,
        files=["steps.parquet"] + (["poses.parquet"] if ro.poses is not None else []),
        frames_note="policy camera images at each action-chunk start (the frames the policy saw)")
    frames = extras.get("frames") or []
    if frames:
        import imageio.v2 as imageio

        imageio.mimsave(out / "policy_view.gif", [np.asarray(f) for f in frames], duration=0.4, loop=0)
        manifest["files"].append("policy_view.gif")
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2))
    return out


def _jsonable(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, (np.floating, float)):
            v = float(v)
            v = v if np.isfinite(v) else str(v)  # inf open_ratio → "inf" (JSON has no inf)
        elif isinstance(v, (np.integer,)):
            v = int(v)
        elif isinstance(v, np.bool_):
            v = bool(v)
        out[k] = v
    return out


def sweep_report_html(rows: list[dict]) -> str:
    """One row per α multiplier: spec, metrics, and deltas vs the first (α = 0) row."""
    if not rows:
        return ""
    base = rows[0]["metrics"]
    keys = ("mean_disp", "max_height", "open_ratio", "success")
    head = "".join(f"<th>{k}</th><th>Δ</th>" for k in keys)
    body = []
    for r in rows:
        m = r["metrics"]
        cells = "".join(f"<td>{format_metric(m.get(k))}</td><td>{format_metric(metric_delta(m.get(k), base.get(k)))}</td>" for k in keys)
        body.append(f"<tr><td>×{r['multiplier']:g}</td><td style='max-width:140px;overflow:hidden'>"
                    f"{html.escape(r['spec'])}</td>{cells}</tr>")
    return (f"<div id='vlalens-sweep' style='font:11px monospace;overflow-x:auto'><b>sweep report</b>"
            f"<table><tr><th>α×</th><th>spec</th>{head}</tr>{''.join(body)}</table></div>")
