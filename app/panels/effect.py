"""The effect list (#11 item 5): the neurons that move a chosen action metric most at the *current*
observation, by attribution patching (core.analysis.attribution), each with its sign and one click from
the steering with that sign; and the direction scan (core.analysis.direction_scan, as `vlalens direction
scan`): per layer, how far a saved direction for the metric beats random directions of its norm at this
frame, with the best layer's direction one click from the steering. Both run in the rollout worker (it owns
the sim and the model)."""

from __future__ import annotations

import html

from app.panels import bars_html, stacked_html
from core.analysis.contrasts import CONTRASTS
from core.experiments.figures_analysis import KIND_COLOURS

NOTHING = "–"
SCAN_ALPHA = 5.0  # the scan's ±α and the α of the added steer (the study's fixed α at the text positions)
SCAN_LAYERS = 12  # the scan's last layer: the manner words act through layers 0-7 (docs/results/inputs.md)
# Random directions per layer: at 4 a z has 3 degrees of freedom and the best of 13 layers beats it by chance;
# 10 (the study's scan, batched in the same forward pass) puts the rank p's floor at 1/11.
SCAN_RANDOM = 10


def direction_for(metric: str) -> str | None:
    """The first saved direction built for `metric` (shipped ones first), None when there is none."""
    from core.analysis.directions import load_direction, saved_directions

    for name, f in saved_directions().items():
        try:
            if load_direction(str(f)).metric == metric:
                return name
        except (ValueError, OSError, KeyError):
            continue
    return None


def scan_rows(df) -> list[tuple[str, float]]:
    """(layer, mean z·sign(α)) per scanned layer: how consistently the direction beats random ones there."""
    from core.analysis.direction_scan import layer_scores

    return [(f"L{int(l)}", float(v)) for l, v in layer_scores(df).items()]


def effect_rows(df, top: int = 10) -> list[tuple[str, float]]:
    """(signed ref, signed score) of the top neuron rows: `L25:1187-` = steer its negative side."""
    rows = df[df["kind"] == "neuron"].head(top)
    return [(r.ref, float(r.sign * r.score)) for r in rows.itertuples()]


class EffectPanel:
    def __init__(self, gui, compute=None, on_pick=None, top: int = 10, scan=None, on_add=None, tokens=None):
        """compute(metric, contrast, done) runs the attribution (in the worker) and calls done(df, error);
        contrast None: the metric's own (core.analysis.contrasts.contrast_for, as `vlalens attribute`).
        scan(direction, metric, done) runs the direction scan at this frame (direction None: build the one for
        the toward: metric at this frame first); on_add(spec) adds a steer; tokens(metric,
        done) runs the token-type attribution at this frame (core.analysis.token_attribution)."""
        self.compute_fn, self.on_pick, self.top = compute, on_pick, top
        self.scan_fn, self.on_add, self.best, self.tokens_fn = scan, on_add, None, tokens
        self.metric = gui.add_dropdown("metric", options=list(CONTRASTS), initial_value="speed")
        self.button = gui.add_button("rank neurons at this frame")
        self.picks = gui.add_button_group("add", options=[NOTHING], hint="add to steering with this sign")
        self.out = gui.add_html("<i>attribution of the chosen metric to every VLM neuron at the current "
                                "observation (~2 s per frame)</i>")
        self.tokens_button = gui.add_button("split by token type at this frame")
        self.tokens_out = gui.add_html("<i>the metric's contrast attributed to image, text and state tokens per "
                                       "layer (vlalens attribute --by token; a few s)</i>")
        self.scan_button = gui.add_button("scan directions at this frame")
        self.add_best = gui.add_button("add the best layer's direction", disabled=True)
        self.scan_out = gui.add_html(f"<i>per layer: the saved direction for this metric against {SCAN_RANDOM} random "
                                     f"directions of its norm, layers 0–{SCAN_LAYERS}, α = ±{SCAN_ALPHA:g} at the text "
                                     "tokens (~1 min; the rollout waits)</i>")
        self.button.on_click(lambda _: self.compute())
        self.picks.on_click(lambda e: self.pick(e.target.value))
        self.tokens_button.on_click(lambda _: self.split_tokens())
        self.scan_button.on_click(lambda _: self.scan())
        self.add_best.on_click(lambda _: self.add_best_direction())

    def set_objects(self, words: list[str]) -> None:
        """The scene's objects as `toward:OBJ` metrics beside the manner metrics (the current one kept)."""
        options = [*CONTRASTS, *(f"toward:{w.replace(' ', '_')}" for w in words)]
        value = self.metric.value if self.metric.value in options else "speed"
        self.metric.options = options
        self.metric.value = value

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

    # ----- token types ------------------------------------------------------------------------
    def split_tokens(self) -> None:
        self.tokens_button.disabled = True
        self.tokens_out.content = f"<i>attributing {html.escape(self.metric.value)} to token types…</i>"
        self.tokens_fn(self.metric.value, self.show_tokens)

    def show_tokens(self, df, error=None) -> None:
        from core.analysis.token_attribution import by_kind, headline

        self.tokens_button.disabled = False
        if error:
            self.tokens_out.content = f"<b>token split failed:</b> {html.escape(str(error))}"
            return
        kinds = by_kind(df)
        rows = [(f"L{int(l)}", {k: float(g.loc[g["kind"] == k, "attribution"].sum()) for k in KIND_COLOURS})
                for l, g in kinds.groupby("layer")]
        a = df.attrs
        self.tokens_out.content = (f"<div id='vlalens-tokens'><div style='font:11px sans-serif'><b>"
                                   f"{html.escape(headline(kinds, a['metric']))}</b> ({a['n_frames']} frame, "
                                   f"{a['wall_s']:g} s)</div>{stacked_html(rows, KIND_COLOURS, 'per layer')}</div>")

    # ----- the direction scan ------------------------------------------------------------------
    def scan(self, then_add: bool = False) -> None:
        """Scan the saved direction for the metric at this frame; for toward:OBJ without one, build it here
        first (CAA at this frame, saved as toward_OBJ). `then_add`: add the best layer's direction after."""
        metric = self.metric.value
        name = direction_for(metric)
        if name is None and not metric.startswith("toward:"):
            self.scan_out.content = (f"<b>no saved direction for {html.escape(metric)}</b>: build one with "
                                     f"<code>vlalens direction build --name NAME --metric {html.escape(metric)}</code>")
            return
        self.scan_button.disabled, self.add_best.disabled, self.best = True, True, None
        self.scan_out.content = (f"<i>scanning {html.escape(name)}…</i>" if name else
                                 f"<i>building the direction for {html.escape(metric)} at this frame, then scanning…</i>")
        self.scan_fn(name, metric, lambda df, error=None: self.show_scan(df, error, then_add))

    def steer_towards(self, word: str) -> None:
        """The task panel's "steer towards": this object's toward: metric, scanned, its best layer added."""
        self.metric.value = f"toward:{word.replace(' ', '_')}"
        self.scan(then_add=True)

    def show_scan(self, df, error=None, then_add: bool = False) -> None:
        from core.analysis.direction_scan import best_layer

        self.scan_button.disabled = False
        if error:
            self.scan_out.content = f"<b>scan failed:</b> {html.escape(str(error))}"
            return
        a = df.attrs
        self.best = (a["direction"], best_layer(df), a["positions"])
        n = a["n_random"]
        head = (f"{html.escape(a['direction'])} ({html.escape(a['metric'])}) against {n} random directions "
                f"({a['cov']}) of its norm, {a['n_frames']} frame{'s' * (a['n_frames'] > 1)}, {a['wall_s']:g} s; bar = mean z·sign(α), the "
                f"random directions' sd it beats their mean by, the α's way (their spread, not a test); "
                f"best L{self.best[1]}, rank p = {a['best_p']:.2f} among the random directions' own best layers "
                f"(smallest possible {1 / (n + 1):.2f})")
        self.scan_out.content = (f"<div id='vlalens-scan'><div style='font:11px sans-serif'>{head}</div>"
                                 f"{bars_html(scan_rows(df), '#17becf', 'layers')}</div>")
        self.add_best.disabled = False
        if then_add:
            self.add_best_direction()

    def best_spec(self) -> str | None:
        if self.best is None:
            return None
        name, layer, pos = self.best
        return f"dir:L{layer}:v={name}@{SCAN_ALPHA:g}" + (f"[pos={pos}]" if pos != "all" else "")

    def add_best_direction(self) -> None:
        spec = self.best_spec()
        if spec and self.on_add:
            self.on_add(spec)
