"""SAE feature co-activation (steered − unsteered latents): intended features highlighted, inadvertent
ones ranked. Updated once per action chunk during an SAE-steered rollout (latents recorded by the
worker's SaeEdit hooks); bars are HTML so that an update is a small message. One click on an
inadvertent feature adds it to the steering with the sign that cancels it (−α for one the steer
raised, +α for one it lowered). The bars belong to the spec that ran: once the spec changes they are
marked as that spec's (dimmed), and cleared when the new spec has no SAE steer at all."""

from __future__ import annotations

import html
import threading

from app.panels import bars_html

NOTHING = "–"
PLACEHOLDER = "<div id='vlalens-coact'><i>SAE co-activation: run an SAE-steered rollout</i></div>"


class CoactivationPanel:
    def __init__(self, gui, on_pick=None, top: int = 10, alpha: float = 5.0):
        self.on_pick, self.top, self.alpha = on_pick, top, alpha
        self.out = gui.add_html(PLACEHOLDER)
        self.picks = gui.add_button_group("cancel", options=[NOTHING],
                                          hint="add an inadvertent feature with the sign that cancels it")
        self._signs: dict[str, float] = {}
        self._lock = threading.Lock()  # updates come from the worker, spec changes from the UI threads
        self.spec, self._bars = None, ""  # the spec the bars were recorded under, and their html
        self.picks.on_click(lambda e: self.pick(e.target.value))

    def update(self, latents, intended, spec: str | None = None) -> None:
        if latents is None:
            return
        from core.sae.coactivation import coactivation_table

        z_steered, z_base = latents
        df = coactivation_table(z_steered, z_base, intended=intended, top=self.top)
        good = [(f"F{r.feature} ✓", r.mean_diff) for r in df.itertuples() if r.intended]
        bad = [(f"#{int(r.rank_inadvertent)} F{r.feature}", r.mean_diff) for r in df.itertuples() if not r.intended]
        with self._lock:
            self.spec = spec
            self._bars = bars_html(good, '#2ca02c', 'intended') + bars_html(bad, '#d62728', 'inadvertent (ranked)')
            self.out.content = f"<div id='vlalens-coact'>{self._bars}</div>"
        signs = {}
        for r in df.itertuples():
            if not r.intended and r.mean_diff != 0:
                signs[f"{'−' if r.mean_diff > 0 else '+'}F{r.feature}"] = -1.0 if r.mean_diff > 0 else 1.0
            if len(signs) >= 6:
                break
        if signs and list(signs) != list(self._signs):
            self._signs = signs
            self.picks.options = list(signs)

    def spec_changed(self, spec: str) -> None:
        """Bars of another spec: marked as such (dimmed); none at all when `spec` has no SAE steer."""
        from core.steering.spec import SpecError, parse_spec

        with self._lock:
            if not self._bars or spec == self.spec:
                return
            try:
                sae = any(s.kind in ("sae", "random_vector") for s in parse_spec(spec))
            except SpecError:
                sae = False
            if not sae:
                self.spec, self._bars = None, ""
                self.out.content = ("<div id='vlalens-coact'><i>SAE co-activation: the spec has no SAE steer "
                                    "(bars cleared); run an SAE-steered rollout</i></div>")
                self._signs = {}
                self.picks.options = [NOTHING]
                return
            self.out.content = (f"<div id='vlalens-coact'><div style='font:11px sans-serif;color:#c92a2a'>"
                                f"stale: recorded under {html.escape(repr(self.spec))}, not the current spec; "
                                f"run to update</div><div style='opacity:.4'>{self._bars}</div></div>")

    def pick(self, option: str) -> None:
        if self.on_pick and option in self._signs:
            self.on_pick(option[1:], self._signs[option] * self.alpha)
