"""`concept:` — the top-k signed neurons of a keyword concept (core.analysis.concepts), clamped or
added like `clamp:`/`add:` once resolved on a model.

    concept:fast/3@10             top-3 'fast' neurons of the steerable VLM layers, each set to sign·10
    concept:fast/3/L21-26@10      … of layers 21..26 only (inclusive)
    concept:fast/3@10[op=add]     add sign·10 instead of clamping

Resolution reads the model's value-vector projection (cached on disk by core.analysis.vocab), so
the same spec on another checkpoint names other neurons; results rows record the resolved ones."""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field
from typing import ClassVar

from core.steering.grammar import (NeuronRef, SpecError, Window, format_alpha, format_options, parse_alpha, parse_int,
                                   parse_range, parse_window, split_alpha, split_options)
from core.steering.kinds.neuron import NeuronSteer
from core.steering.registry import Steer, register_steer

_RESOLVED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # model -> {(concept, k, range): refs}


@register_steer
@dataclass(frozen=True)
class ConceptSteer(Steer):
    concept: str
    count: int
    alpha: float
    layer_range: tuple[int, int] | None = None  # inclusive; None = the model's steerable VLM layers
    op: str = "clamp"
    window: Window = field(default_factory=Window)

    kind: ClassVar[str] = "concept"
    words: ClassVar[tuple[str, ...]] = ("concept",)
    example: ClassVar[str] = "concept:fast/3@10"

    @classmethod
    def parse(cls, word: str, body: str, text: str) -> ConceptSteer:
        from core.analysis.concepts import load_keywords

        body, opts = split_options(body, text, {"pos", "steps", "op"})
        head, alpha = split_alpha(body, text)
        parts = head.split("/")
        if len(parts) not in (2, 3):
            raise SpecError(f"{text!r}: expected concept:<name>/<k>[/L<a>-<b>]@alpha, e.g. {cls.example}")
        known = load_keywords()
        if parts[0] not in known:
            raise SpecError(f"concept {parts[0]!r} in {text!r}: expected one of {', '.join(sorted(known))} "
                            f"(assets/keywords.yaml)")
        count = parse_int(parts[1], "count", text)
        if count < 1:
            raise SpecError(f"count {count} in {text!r} must be at least 1")
        layer_range = None
        if len(parts) == 3:
            if not parts[2].startswith("L"):
                raise SpecError(f"layer range {parts[2]!r} in {text!r}: expected L<a>-<b> with a <= b (inclusive)")
            layer_range = parse_range(parts[2][1:], "layer range", text)
        op = opts.get("op", "clamp")
        if op not in ("clamp", "add"):
            raise SpecError(f"op={op!r} in {text!r}: expected 'clamp' or 'add'")
        return cls(parts[0], count, parse_alpha(alpha, text), layer_range, op, parse_window(opts, text))

    def format(self) -> str:
        rng = f"/L{self.layer_range[0]}-{self.layer_range[1]}" if self.layer_range else ""
        extra = [f"op={self.op}"] if self.op != "clamp" else []
        return (f"concept:{self.concept}/{self.count}{rng}@{format_alpha(self.alpha)}"
                f"{format_options(self.window, extra)}")

    def validate(self, model) -> None:
        if not math.isfinite(self.alpha):
            raise SpecError(f"alpha {self.alpha} must be finite")
        if self.layer_range:
            for layer in self.layer_range:
                model.check_layer("vlm", layer)

    def neurons(self, model) -> tuple[NeuronRef, ...]:
        """The concept's top-`count` signed neurons on `model` (memoised per model)."""
        self.validate(model)
        steerable = model.info.steerable_vlm_layers
        a, b = self.layer_range or (steerable[0], steerable[-1])
        key = (self.concept, self.count, a, b)
        memo = _RESOLVED.setdefault(model, {})
        if key not in memo:
            from core.analysis.concepts import cluster
            from core.analysis.vocab import project_all

            proj = project_all(model.language_weights(), final_norm=True, progress=False)
            found = cluster(proj, self.concept, k=self.count, layers=(a, b))
            if len(found) < self.count:
                raise SpecError(f"{self.format()!r}: only {len(found)} neurons in layers {a}..{b} score for "
                                f"concept {self.concept!r}; ask for at most {len(found)}")
            memo[key] = tuple(found)
        return memo[key]

    def resolve(self, model) -> NeuronSteer:
        return NeuronSteer(self.op, self.neurons(model), self.alpha, self.window)

    def hooks(self, model, record: bool = False) -> list:
        return self.resolve(model).hooks(model, record)
