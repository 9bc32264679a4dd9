"""`random:` — random neurons clamped to sign·α (op=add: sign·α added): the matched control for a neuron cluster.

    random:5@5#3              5 neurons drawn (seed 3) from the steerable VLM layers
    random:5/L21-26@5#3       … from layers 21..26 (inclusive)
    random:L25-,L27-,L24-@10#3  one neuron in each listed layer, with that sign (a cluster's pattern)
    random:~fast/3@10#3       the pattern of `concept:fast/3` on the model at hand (same draw as
                              listing its layers and signs), so a control matches on any checkpoint
    random:L25-@3#0[op=add]   add sign·α instead of clamping (the control for an `add:` steer)

A draw resolves to concrete neurons with a seeded numpy generator, so a results row names exactly
what was clamped (`resolve`), and draw d of a sweep is seed d (`with_draw`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import ClassVar

import numpy as np

from core.steering.grammar import (NeuronRef, SpecError, Window, format_alpha, format_options, parse_alpha, parse_int,
                                   parse_range, parse_signed_layer, parse_window, split_alpha, split_options,
                                   split_seed)
from core.steering.kinds.neuron import NeuronSteer
from core.steering.registry import Steer, register_steer


@register_steer
@dataclass(frozen=True)
class RandomSteer(Steer):
    alpha: float
    seed: int
    count: int = 0
    layer_range: tuple[int, int] | None = None  # inclusive
    layers: tuple[int, ...] = ()  # one neuron per entry: same count per layer as a cluster
    signs: tuple[int, ...] = ()  # one per entry of `layers`; () = all +1
    match: str = ""  # a concept cluster ("fast/3", "fast/3/L21-26") whose layers and signs to copy
    window: Window = field(default_factory=Window)
    op: str = "clamp"  # or "add", like the steer it controls

    kind: ClassVar[str] = "random"
    words: ClassVar[tuple[str, ...]] = ("random",)
    example: ClassVar[str] = "random:L25-,L27-,L24-@10#0"
    drawable: ClassVar[bool] = True
    control_for: ClassVar[tuple[str, ...]] = ("neuron", "concept")

    @classmethod
    def parse(cls, word: str, body: str, text: str) -> RandomSteer:
        body, opts = split_options(body, text, {"pos", "steps", "op"})
        head, tail = split_alpha(body, text)
        alpha, seed = split_seed(tail, text, "random:5@5#0")
        op = opts.get("op", "clamp")
        if op not in ("clamp", "add"):
            raise SpecError(f"op={op!r} in {text!r}: expected 'clamp' or 'add'")
        common = dict(alpha=parse_alpha(alpha, text), seed=parse_int(seed, "seed", text),
                      window=parse_window(opts, text), op=op)
        if head.startswith("~"):
            from core.steering.kinds.concept import ConceptSteer

            ConceptSteer.parse("concept", f"{head[1:]}@0", text)  # the same checks as concept:
            return cls(match=head[1:], **common)
        if head.startswith("L"):
            pairs = [parse_signed_layer(x, text) for x in head.split(",")]
            signs = tuple(s for _, s in pairs)
            return cls(layers=tuple(l for l, _ in pairs), signs=signs if -1 in signs else (), **common)
        count, sep, rng = head.partition("/")
        layer_range = None
        if sep:
            if not rng.startswith("L"):
                raise SpecError(f"layer range {rng!r} in {text!r}: expected L<a>-<b> with a <= b (inclusive)")
            layer_range = parse_range(rng[1:], "layer range", text)
        n = parse_int(count, "count", text)
        if n < 1:
            raise SpecError(f"count {n} in {text!r} must be at least 1")
        return cls(count=n, layer_range=layer_range, **common)

    def format(self) -> str:
        if self.match:
            head = f"~{self.match}"
        elif self.layers:
            signs = self.signs or (1,) * len(self.layers)
            head = ",".join(f"L{l}{'-' if s < 0 else ''}" for l, s in zip(self.layers, signs))
        else:
            head = str(self.count) + (f"/L{self.layer_range[0]}-{self.layer_range[1]}" if self.layer_range else "")
        extra = [f"op={self.op}"] if self.op != "clamp" else []
        return f"random:{head}@{format_alpha(self.alpha)}#{self.seed}{format_options(self.window, extra)}"

    def validate(self, model) -> None:
        if not math.isfinite(self.alpha):
            raise SpecError(f"alpha {self.alpha} must be finite")
        if self.signs and len(self.signs) != len(self.layers):
            raise SpecError(f"{self.format()!r}: {len(self.signs)} signs for {len(self.layers)} layers")
        for layer in self.layers or ():
            model.check_layer("vlm", layer)
        if self.layer_range:
            model.check_layer("vlm", self.layer_range[0])
            model.check_layer("vlm", self.layer_range[1])

    def resolve(self, model) -> NeuronSteer:
        """The concrete neurons: seeded, distinct, from the steerable VLM layers (or the listed ones)."""
        self.validate(model)
        if self.match:
            refs = self.matched_cluster().neurons(model)
            return replace(self, match="", layers=tuple(r.layer for r in refs),
                           signs=tuple(r.sign for r in refs)).resolve(model)
        rng = np.random.default_rng(self.seed)
        d_mlp = model.info.d_mlp
        if self.layers:
            layers = list(self.layers)
        else:
            steerable = model.info.steerable_vlm_layers
            lo, hi = self.layer_range or (steerable[0], steerable[-1])
            layers = list(rng.integers(lo, hi + 1, size=self.count))
        signs = self.signs or (1,) * len(layers)
        chosen: set[tuple[int, int]] = set()
        refs = []
        for layer, sign in zip(layers, signs):
            while True:
                idx = int(rng.integers(0, d_mlp))
                if (int(layer), idx) not in chosen:
                    chosen.add((int(layer), idx))
                    refs.append(NeuronRef(int(layer), idx, sign=sign))
                    break
        return NeuronSteer(self.op, tuple(refs), self.alpha, self.window)

    def matched_cluster(self):
        """The concept steer whose pattern a `random:~…` steer copies."""
        from core.steering.kinds.concept import ConceptSteer

        return ConceptSteer.parse("concept", f"{self.match}@{format_alpha(self.alpha)}", self.format())

    def hooks(self, model, record: bool = False) -> list:
        return self.resolve(model).hooks(model, record)

    def with_draw(self, draw: int) -> RandomSteer:
        return replace(self, seed=int(draw))

    @classmethod
    def control_of(cls, steer, draw: int) -> RandomSteer | None:
        """A neuron steer: one random neuron in each of its layers, same signs and op
        (`random:L25-,L27@α#draw`; VLM neurons only: random draws come from the VLM). A concept steer:
        `random:~concept/k@α#draw`, the layers and signs of its cluster on the model at hand."""
        if steer.kind == "concept":
            rng = f"/L{steer.layer_range[0]}-{steer.layer_range[1]}" if steer.layer_range else ""
            return cls(steer.alpha, int(draw), match=f"{steer.concept}/{steer.count}{rng}", window=steer.window,
                       op=steer.op)
        if any(r.module != "vlm" for r in steer.neurons):
            return None
        signs = tuple(r.sign for r in steer.neurons)
        return cls(steer.alpha, int(draw), layers=tuple(r.layer for r in steer.neurons),
                   signs=signs if -1 in signs else (), window=steer.window, op=steer.op)
