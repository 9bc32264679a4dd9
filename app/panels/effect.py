"""The effect list (#11 item 5): the neurons that move a chosen action metric most at the *current*
observation, by attribution patching (core.analysis.attribution), each with its sign and one click from
the steering with that sign. Computed in the rollout worker (it owns the sim and the model)."""

from __future__ import annotations

import html

from app.panels import bars_html
from core.analysis.contrasts import CONTRASTS

NOTHING = "–"


def effect_rows(df, top: int = 10) -> list[tuple[str, float]]:
    """(signed ref, signed score) of the top neuron rows: `L25:1187-` = steer its negative side."""
    rows = df[df["kind"] == "neuron"].head(top)
    return [(r.ref, float(r.sign * r.score)) for r in rows.itertuples()]


class EffectPanel:
    def __init__(self, gui, compute=None, on_pick=None, top: int = 10):
        """compute(metric, contrast, done) runs the attribution (in the worker) and calls done(df, error);
        contrast None: the metric's own (core.analysis.contrasts.contrast_for, as `vlalens attribute`)."""
        self.compute_fn, self.on_pick, self.top = compute, on_pick, top
        self.metric = gui.add_dropdown("metric", options=list(CONTRASTS), initial_value="speed")
        self.button = gui.add_button("rank neurons at this frame")
        self.picks = gui.add_button_group("add", options=[NOTHING], hint="add to steering with this sign")
        self.out = gui.add_html("<i>attribution of the chosen metric to every VLM neuron at the current "
                                "observation (~2 s per frame)</i>")
        self.button.on_click(lambda _: self.compute())
        self.picks.on_click(lambda e: self.pick(e.target.value))

    def compute(self) -> None:
        metric = self.metric.value
        self.button.disabled = True
        self.out.content = f"<i>attributing {html.escape(metric)}…</i>"
        self.compute_fn(metric, None, self.show)

    def show(self, df, error=None) -> None:
        self.button.disabled = False
        if error:
            self.out.content = f"<b>attribution failed:</b> {html.escape(str(error))}"
            return
        rows = effect_rows(df, self.top)
        a = df.attrs
        pos, neg = a.get("prompts") or a["contrast"]  # the filled-in instructions, not the {t} templates
        head = (f"{a.get('metric')}: “{html.escape(pos)}” {a.get('metric_pos') or 0.0:+.3f} vs "
                f"“{html.escape(neg)}” {a.get('metric_neg') or 0.0:+.3f}; bar = sign · |attribution|, "
                f"+ raises the metric")
        self.out.content = (f"<div id='vlalens-effect'><div style='font:11px sans-serif;overflow-wrap:anywhere'>"
                            f"{head}</div>{bars_html(rows, '#9467bd', 'top neurons')}</div>")
        if rows:
            self.picks.options = [r for r, _ in rows]

    def pick(self, ref: str) -> None:
        if self.on_pick and ref != NOTHING:
            self.on_pick(ref, 5.0)
