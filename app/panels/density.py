"""Layer semantic density with its null baseline: static plotly bars (computed once on request)."""

from __future__ import annotations


def density_figure(rows: list[dict]):
    import plotly.graph_objects as go

    layers = [r["layer"] for r in rows]
    fig = go.Figure()
    for key, color in (("lexical", "#1f77b4"), ("lexical_null", "#9ecae1"), ("embedding", "#ff7f0e"),
                       ("embedding_null", "#fdd0a2")):
        if rows and key in rows[0]:
            fig.add_bar(x=layers, y=[r[key] for r in rows], name=key, marker_color=color)
    fig.update_layout(barmode="group", height=260, margin=dict(t=30, b=30, l=40, r=10), template="plotly_white",
                      title="semantic density per layer (null = random directions, each layer's mean and covariance)", xaxis_title="layer")
    return fig


class DensityPanel:
    def __init__(self, gui, model):
        self.model, self.gui = model, gui
        with gui.add_folder("Semantic density", expand_by_default=False):
            self.button = gui.add_button("compute density")
            self.note = gui.add_markdown("")
            self.plot = None
        self.button.on_click(lambda _: self.compute())

    def compute(self) -> None:
        from core.analysis.density import semantic_density
        from core.progress import listen

        def hear(what: str, done: int, total: int) -> None:
            self.note.content = f"computing: {what} · {done}/{total}"

        self.button.disabled = True
        self.note.content = "computing… (first time on a model: several minutes, then cached)"
        try:
            with listen(hear):
                rows = semantic_density(self.model.language_weights(), progress=False)
            fig = density_figure(list(rows))
            if self.plot is None:
                self.plot = self.gui.add_plotly(fig, aspect=1.4, order=self.note.order + 0.01)
            else:
                self.plot.figure = fig
            self.note.content = ""
        except Exception as e:
            self.note.content = f"**density failed:** {type(e).__name__}: {e}"
        finally:
            self.button.disabled = False
