"""The direction tab: pick a saved residual direction (core/analysis/directions.py), its layer, positions and α,
see what it is (core/analysis/direction_explain.py: logit-lens tokens, aligned value vectors, SAE features), and add it to the
steering — as a fixed-α `dir:` steer, or with a target speed as a `target:` controller that the live rollout
runs once per chunk (app/worker.py feeds it the measured speed)."""

from __future__ import annotations

import html

from app.panels import bars_html


def direction_names() -> list[str]:
    from core.analysis.directions import saved_directions

    return sorted(saved_directions()) or ["–"]


def direction_spec(name: str, layer: int, pos: str, alpha: float, target: float = 0.0, ref: float = 5.2) -> str:
    """The steer the widgets mean: `dir:…@α[pos=…]`, wrapped in `target:ratio(…)[ref=…]` when target > 0 (then α
    is where the controller starts; ref 0: no ref=, each chunk's unsteered twin is the reference)."""
    from core.steering.grammar import format_alpha

    opts = f"[pos={pos}]" if pos != "all" else ""
    steer = f"dir:L{int(layer)}:v={name}@{format_alpha(round(float(alpha), 3))}{opts}"
    if target > 0:
        fixed = f"[ref={format_alpha(round(float(ref), 3))}]" if ref > 0 else ""
        return f"target:{format_alpha(round(float(target), 3))}({steer}){fixed}"
    return steer


def explanation_html(ex: dict) -> str:
    lens = " ".join(html.escape(repr(t["token"])) for t in ex["logit_lens"]["pos"][:8])
    neg = " ".join(html.escape(repr(t["token"])) for t in ex["logit_lens"]["neg"][:8])
    parts = [f"<div id='vlalens-direction' style='font:11px sans-serif;overflow-wrap:anywhere'>"
             f"<b>{html.escape(ex['direction'])}</b> at {html.escape(ex['hook'])}, norm {ex['norm']:.2f}; a random "
             f"direction's cosine has sd {ex['cos_null_sd']:.3f}<br>logit lens +: {lens}<br>logit lens −: {neg}</div>",
             bars_html([(r["neuron"], r["cos"]) for r in ex["top_neurons"][:8]], "#2ca02c", "value vectors along it (cos)")]
    s = ex.get("sae")
    if s:
        parts.append(bars_html([(f"F{r['feature']}", r["cos"]) for r in s["features"][:8]], "#ff7f0e",
                               f"SAE features at {s['hook']} (the direction's L{s['direction_layer']})"))
    return "".join(parts)


class DirectionPanel:
    def __init__(self, gui, model, on_add=None, on_target=None):
        """on_add(spec) adds a steer to the steering (the controls' spec); on_target(ratio) moves the target of
        the steering's target: controllers (the live rollout's next chunk aims at it)."""
        self.model, self.on_add, self.on_target = model, on_add, on_target
        steerable = list(model.info.steerable_vlm_layers)
        self.name = gui.add_dropdown("direction", options=direction_names())
        self.layer = gui.add_slider("layer", min=steerable[0], max=steerable[-1], step=1, initial_value=min(2, steerable[-1]))
        self.pos = gui.add_dropdown("positions", options=["text", "all", "image", "state"], initial_value="text")
        self.alpha = gui.add_slider("direction α", min=-20.0, max=20.0, step=0.5, initial_value=5.0)
        self.target = gui.add_slider("target speed ×", min=0.0, max=2.0, step=0.05, initial_value=0.0,
                                     hint="0 = off; else a controller sets α per chunk to reach this × ref")
        self.ref = gui.add_number("ref mm/step", initial_value=5.2, min=0.0, max=100.0, step=0.1,
                                  hint="the unsteered speed (a baseline rollout's mean_disp × 1000); 0 = each chunk's "
                                       "unsteered twin (a second model pass per chunk)")
        self.add = gui.add_button("add to steering")
        self.explain_button = gui.add_button("explain")
        self.out = gui.add_html("<i>a saved residual direction (`vlalens direction build`); explain = its logit-lens "
                                "tokens, the value vectors and SAE features along it</i>")
        self.add.on_click(lambda _: self.add_steer())
        self.explain_button.on_click(lambda _: self.explain())
        self.target.on_update(lambda _: self.retarget())

    def spec(self) -> str:
        return direction_spec(self.name.value, self.layer.value, self.pos.value, self.alpha.value,
                              self.target.value, self.ref.value)

    def retarget(self) -> None:
        if self.on_target and self.target.value > 0:
            self.on_target(float(self.target.value))

    def add_steer(self) -> None:
        if self.on_add and self.name.value != "–":
            self.on_add(self.spec())

    def explain(self) -> None:
        from core.analysis.direction_explain import explain
        from core.analysis.directions import cached_direction

        self.explain_button.disabled = True
        try:
            ex = explain(self.model, cached_direction(self.name.value), int(self.layer.value), k=8)
            self.out.content = explanation_html(ex)
        except (ValueError, IndexError, KeyError, OSError) as e:
            self.out.content = f"<b>explain failed:</b> {html.escape(str(e))}"
        finally:
            self.explain_button.disabled = False
