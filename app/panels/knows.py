"""What the policy knows (Analyse → Knows): per-layer probe scores beside their control tasks, read from a
`vlalens probe fit` results dir, and the failure meter the next rollout runs with (`vlalens probe failure
--save`). Both are computed by the CLI; the panel shows them."""

from __future__ import annotations

from pathlib import Path


class KnowsPanel:
    def __init__(self, gui):
        self.gui, self.results = gui, None
        self.source = gui.add_text("probe results", initial_value="", hint="a `vlalens probe collect` dir after `probe fit`")
        self.load = gui.add_button("load probes")
        self.label = gui.add_dropdown("label", options=("—",), initial_value="—")
        self.note = gui.add_markdown("")
        self.meter_path = gui.add_text("failure meter", initial_value="",
                                       hint="PATH of `vlalens probe failure DIR --save PATH`: the next rollout draws "
                                            "its failure risk and alarm in the metrics chart (empty: off)")
        import plotly.graph_objects as go

        # Made here, inside the tab: a plot added later would land in whatever container is current then.
        self.plot = gui.add_plotly(go.Figure(), aspect=1.4, visible=False)
        self.load.on_click(lambda _: self.load_results(self.source.value))
        self.label.on_update(lambda _: self.show())

    def load_results(self, root: str) -> None:
        import pandas as pd

        path = Path(root.strip()) / "probes.csv"
        if not path.exists():
            self.note.content = f"**no probes:** {path} does not exist (run `vlalens probe fit {root.strip() or 'DIR'}`)"
            return
        self.results = pd.read_csv(path)
        labels = list(dict.fromkeys(self.results["label"]))
        self.label.options = labels
        self.label.value = labels[0]
        self.show()

    def show(self) -> None:
        from core.analysis.probes import probe_figure

        if self.results is None or self.label.value not in set(self.results["label"]):
            return
        rows = self.results[self.results["label"] == self.label.value]
        best = rows.loc[rows["selectivity"].idxmax()]
        flat = rows[rows["ci_low"] <= rows["control_ci_high"]]
        self.note.content = (f"best selectivity: L{best['layer']} {best['group']} {best['score']:.2f} vs control "
                             f"{best['control']:.2f} ({int(best['n_rollouts'])} rollouts); {len(flat)} of {len(rows)} "
                             f"probes are no better than their control (intervals overlap)")
        self.plot.figure = probe_figure(self.results, self.label.value)
        self.plot.visible = True

    def meter(self) -> dict | None:
        """The saved meter named in the panel (None when empty); a bad path raises naming it."""
        from core.analysis.failure import load_meter

        path = self.meter_path.value.strip()
        return load_meter(path) if path else None
