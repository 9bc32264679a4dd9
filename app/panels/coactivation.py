"""SAE feature co-activation (steered − unsteered latents): intended features highlighted, inadvertent
ones ranked. Updated once per action chunk during an SAE-steered rollout (latents recorded by the
worker's SaeEdit hooks); bars are HTML so that an update is a small message."""

from __future__ import annotations

from app.panels import bars_html


class CoactivationPanel:
    def __init__(self, gui, on_pick=None, top: int = 12):
        self.on_pick, self.top = on_pick, top
        with gui.add_folder("SAE co-activation", expand_by_default=False):
            self.out = gui.add_html("<i>run an SAE-steered rollout to see co-activated features</i>")
            self.pickable = gui.add_dropdown("inadvertent", options=["–"], initial_value="–")
            self.add = gui.add_button("add feature to steering")
        self.add.on_click(lambda _: self.pick())

    def update(self, latents, intended) -> None:
        if latents is None:
            return
        from core.sae.coactivation import coactivation_table

        z_steered, z_base = latents
        df = coactivation_table(z_steered, z_base, intended=intended, top=self.top)
        good = [(f"F{r.feature} ✓", r.mean_diff) for r in df.itertuples() if r.intended]
        bad = [(f"#{int(r.rank_inadvertent)} F{r.feature}", r.mean_diff) for r in df.itertuples() if not r.intended]
        self.out.content = (f"<div id='vlalens-coact'>{bars_html(good, '#2ca02c', 120, 'intended')}"
                            f"{bars_html(bad, '#d62728', 120, 'inadvertent (ranked)')}</div>")
        opts = [f"F{r.feature}" for r in df.itertuples() if not r.intended]
        if opts:
            self.pickable.options = opts

    def pick(self) -> None:
        if self.on_pick and self.pickable.value.startswith("F"):
            self.on_pick(self.pickable.value)
