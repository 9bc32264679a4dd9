"""Live metrics: uPlot series (speed, eef height, gripper opening) + an HTML line of scalars.

uPlot, not plotly: a plotly update resends the whole figure; here each update is a few arrays, and we
throttle to ~5 Hz so a fast rollout does not flood the websocket."""

from __future__ import annotations

import time

import numpy as np

from app.panels import format_metric
from core.experiments.compare import ROLLOUT_METRICS, metric_deltas
from core.experiments.rollout import gripper_counts
from core.steering.kinds.target import REACH_CHUNKS


class MetricsPanel:
    def __init__(self, gui, period_s: float = 0.2, aspect: float = 2.2):
        self.period_s, self._last_send = period_s, 0.0
        self.summary = gui.add_html("<i>no rollout yet</i>")
        # Both charts made here, in the panel's own container (uPlot's series are fixed per chart; a chart
        # made later lands in whatever container is current then): the meter's is shown while one runs.
        series = [{"label": "step"},
                  {"label": "speed ×100", "stroke": "#d62728", "width": 2},
                  {"label": "eef z", "stroke": "#1f77b4", "width": 2},
                  {"label": "gripper open", "stroke": "#2ca02c", "width": 2}]
        meter_series = series + [{"label": "failure risk", "stroke": "#9467bd", "width": 2},
                                 {"label": "alarm threshold", "stroke": "#9467bd", "width": 1, "dash": (6.0, 4.0)}]
        # x is the control step, not a time: uPlot's default x scale is UNIX time ("1/1/70 12:00am").
        self._plots = {m: gui.add_uplot(self._empty(len(ss)), tuple(ss), scales={"x": {"time": False}},
                                        axes=({"label": "control step"}, {}), aspect=aspect)
                       for m, ss in ((False, series), (True, meter_series))}
        self.meter, self.plot = False, self._plots[False]
        self._plots[True].visible = False
        self.delta = gui.add_html("")
        self.reset()

    @staticmethod
    def _empty(n: int) -> tuple:
        # Never empty: viser 1.1's uPlot keeps the x range relative to the data's, and an empty x series
        # (min inf, max -inf) turns that state into NaN for good — the chart then never draws.
        return (np.zeros(1),) * n

    def reset(self, meter: bool = False) -> None:
        """A new rollout; `meter`: a failure meter runs beside it (the chart gains its risk line)."""
        self.t, self.speed, self.z, self.grip, self.cmd = [], [], [], [], []
        self.risk, self.tau, self.alarm_step = [], None, None
        self.success, self.prev, self.controller = False, None, None
        if meter != self.meter:
            self.meter, self.plot = meter, self._plots[meter]
            self._plots[not meter].visible, self.plot.visible = False, True
        self.plot.data = self._empty(6 if meter else 4)

    def add(self, rec: dict, force: bool = False, controller=None) -> None:
        """One step; `controller` = the live target: steer, if one runs (its target and α are shown)."""
        self.controller = controller
        pos = np.array([rec["eef_x"], rec["eef_y"], rec["eef_z"]])
        self.speed.append(0.0 if self.prev is None else float(np.linalg.norm(pos - self.prev)))
        self.prev = pos
        self.t.append(rec["step"])
        self.z.append(float(rec["eef_z"]))
        self.grip.append(float(rec["gripper_open"]))
        self.cmd.append(float(rec["gripper_cmd"]))
        self.success = bool(rec["success_so_far"])
        if "failure_risk" in rec:
            self.risk.append(float(rec["failure_risk"]))
            self.tau = rec.get("failure_tau", self.tau)
            if rec.get("failure_alarm") and self.alarm_step is None:
                self.alarm_step = rec["step"]
        now = time.perf_counter()
        if force or now - self._last_send >= self.period_s:
            self.flush()
            self._last_send = now

    def values(self) -> dict:
        return dict(steps=len(self.t), speed=float(np.mean(self.speed)) if self.speed else 0.0,
                    eef_z=self.z[-1] if self.z else 0.0, gripper=self.grip[-1] if self.grip else 0.0,
                    open_ratio=gripper_counts(self.cmd)[2], success=self.success)

    def flush(self) -> None:
        v = self.values()
        data = (np.array(self.t, float), np.array(self.speed) * 100, np.array(self.z), np.array(self.grip))
        if self.meter:
            risk = np.array(self.risk + [0.0] * (len(self.t) - len(self.risk)))
            tau = self.tau if self.tau is not None and np.isfinite(self.tau) else 1.0
            data += (risk, np.full(len(self.t), tau))
        self.plot.data = data if self.t else self._empty(len(data))
        state = "open" if v["gripper"] > 0.5 else "closed"
        self.summary.content = (
            f"<div id='vlalens-metrics' style='font:11px monospace;overflow-wrap:anywhere'>steps {v['steps']} · speed {v['speed']:.4f} m/step · "
            f"eef z {v['eef_z']:.3f} m · gripper {state} ({v['gripper']:.2f}) · open/closed {v['open_ratio']:.2f} · "
            f"success {'yes' if v['success'] else 'no'}{self._controller_text()}{self._meter_text()}</div>")

    def _meter_text(self) -> str:
        if not self.meter or not self.risk:
            return ""
        alarm = (f" · <b style='color:#9467bd'>ALARM at step {self.alarm_step}</b>" if self.alarm_step is not None
                 else " · no alarm")
        return f"<br><span id='vlalens-failure'>failure risk {self.risk[-1]:.2f} (threshold {self.tau:.2f}){alarm}</span>"

    def _controller_text(self) -> str:
        c = self.controller
        if c is None:
            return ""
        last = c.state.chunks[-1] if c.state.chunks else {}
        far = (f" · <b style='color:#c92a2a'>out of reach</b> (α held at ±{c.bound:g} for {REACH_CHUNKS}+ chunks)"
               if c.out_of_reach else "")
        if c.twin:  # the target is the chunk's unsteered twin's speed times the ratio
            now = ("—" if not last else f"{last['ratio']:.2f}× its twin" if "ratio" in last
                   else "its twin stood (α held)")
            goal = "of its unsteered twin"
        else:
            goal, now = f"= {c.ratio * c.ref:.2f} mm/step", f"{last.get('speed', float('nan')):.2f} mm/step"
        return (f"<br><span id='vlalens-target'>target {c.ratio:g}× {goal} · α {c.alpha_now:+.1f} · last chunk "
                f"{now}{far}</span>")

    def show_delta(self, base: dict, steered: dict, controls: list[dict] | None = None,
                   above: dict | None = None) -> None:
        """Compare: steered − baseline for each rollout metric; with matched random controls, their
        mean and how many of them the steered rollout exceeds (`above`, Comparison.above_controls; one
        episode: a rank, not a statistic)."""
        keys, deltas = ROLLOUT_METRICS, metric_deltas(base, steered)  # core's deltas, as `vlalens compare`
        controls, above = controls or [], above or {}

        def ctrl(k):
            vals = [c.get(k) for c in controls]
            if any(v is None or not np.isfinite(float(v)) for v in vals) or above.get(k) is None:
                return "<td>—</td><td>—</td>"
            return f"<td>{format_metric(float(np.mean(vals)))}</td><td>{above[k]}/{len(vals)}</td>"

        head = "<th>random (mean)</th><th>steered above</th>" if controls else ""
        rows = "".join(
            f"<tr><td>{k}</td><td>{format_metric(base.get(k))}</td><td>{format_metric(steered.get(k))}</td>"
            f"<td>{format_metric(deltas[k])}</td>{ctrl(k) if controls else ''}</tr>"
            for k in keys)
        self.delta.content = ("<table id='vlalens-delta' style='font:12px monospace'><tr><th>metric</th><th>baseline</th>"
                              f"<th>steered</th><th>Δ</th>{head}</tr>{rows}</table>")
