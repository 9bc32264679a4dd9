"""SAE feature co-activation (steered − unsteered latents): intended features highlighted, inadvertent
ones ranked. Updated once per action chunk during an SAE-steered rollout (latents recorded by the
worker's SaeEdit hooks); bars are HTML so that an update is a small message. One click on an
inadvertent feature adds it to the steering with the sign that cancels it (−α for one the steer
raised, +α for one it lowered)."""

from __future__ import annotations

from app.panels import bars_html

NOTHING = "–"


class CoactivationPanel:
    def __init__(self, gui, on_pick=None, top: int = 10, alpha: float = 5.0):
        self.on_pick, self.top, self.alpha = on_pick, top, alpha
        self.out = gui.add_html("<div id='vlalens-coact'><i>SAE co-activation: run an SAE-steered rollout</i></div>")
        self.picks = gui.add_button_group("cancel", options=[NOTHING],
                                          hint="add an inadvertent feature with the sign that cancels it")
        self._signs: dict[str, float] = {}
        self.picks.on_click(lambda e: self.pick(e.target.value))

    def update(self, latents, intended) -> None:
        if latents is None:
            return
        from core.sae.coactivation import coactivation_table

        z_steered, z_base = latents
        df = coactivation_table(z_steered, z_base, intended=intended, top=self.top)
        good = [(f"F{r.feature} ✓", r.mean_diff) for r in df.itertuples() if r.intended]
        bad = [(f"#{int(r.rank_inadvertent)} F{r.feature}", r.mean_diff) for r in df.itertuples() if not r.intended]
        self.out.content = (f"<div id='vlalens-coact'>{bars_html(good, '#2ca02c', 'intended')}"
                            f"{bars_html(bad, '#d62728', 'inadvertent (ranked)')}</div>")
        signs = {}
        for r in df.itertuples():
            if not r.intended and r.mean_diff != 0:
                signs[f"{'−' if r.mean_diff > 0 else '+'}F{r.feature}"] = -1.0 if r.mean_diff > 0 else 1.0
            if len(signs) >= 6:
                break
        if signs and list(signs) != list(self._signs):
            self._signs = signs
            self.picks.options = list(signs)

    def pick(self, option: str) -> None:
        if self.on_pick and option in self._signs:
            self.on_pick(option[1:], self._signs[option] * self.alpha)
