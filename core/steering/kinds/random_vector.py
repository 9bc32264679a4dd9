"""`random-vector:` — the matched random control for an SAE steering vector (seed A's vector has none).

    random-vector:L16:~open_close@16#3    a random vector matched to v=open_close (draw 3), added at L16
                                          exactly as sae:L16:v=open_close@16 adds v
    random-vector:L16:~F345,F12@8#3       the control for sae:L16:F345,F12@8: as many other features,
                                          the edit scaled to the same decoded length

Matched (core.sae.vector.matched_random_vector): the same number of nonzero features and the same
values, on features drawn from outside the vector's own, scaled so the decoded residual edit has the
same length. Draw d of a sweep is seed d (`with_draw`), so `draws: 10` gives ten random directions.
Options as for `sae:` add-mode steers: pos, steps, err, sae."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from typing import ClassVar

from core.steering.grammar import (SpecError, Window, format_alpha, format_options, parse_alpha, parse_int,
                                   parse_window, split_alpha, split_options, split_seed)
from core.steering.kinds.sae import SaeSteer
from core.steering.registry import Steer, register_steer


@register_steer
@dataclass(frozen=True)
class RandomVectorSteer(Steer):
    layer: int
    vector: str  # the steering vector (name or path) whose shape the draw copies; "" with features
    alpha: float
    seed: int
    features: tuple[int, ...] = ()  # or: the SAE features (each +α) whose count and push size it copies
    keep_error: bool = True
    sae: str = ""
    window: Window = field(default_factory=Window)

    kind: ClassVar[str] = "random_vector"
    words: ClassVar[tuple[str, ...]] = ("random-vector",)
    example: ClassVar[str] = "random-vector:L16:~open_close@16#0"
    drawable: ClassVar[bool] = True
    control_for: ClassVar[tuple[str, ...]] = ("sae",)

    @classmethod
    def parse(cls, word: str, body: str, text: str) -> RandomVectorSteer:
        body, opts = split_options(body, text, {"pos", "steps", "err", "sae"})
        head, tail = split_alpha(body, text)
        alpha, seed = split_seed(tail, text, cls.example)
        layer, _, target = head.partition(":")
        if not (layer[:1] == "L" and layer[1:].isdigit() and target.startswith("~") and len(target) > 1):
            raise SpecError(f"{text!r}: expected random-vector:L<layer>:~<vector>@alpha#seed or "
                            f"random-vector:L<layer>:~F<i>[,F<j>...]@alpha#seed, e.g. {cls.example}")
        err = opts.get("err", "keep")
        if err not in ("keep", "drop"):
            raise SpecError(f"err={err!r} in {text!r}: expected 'keep' or 'drop'")
        vector, features = target[1:], ()
        if re.fullmatch(r"F\d+(,F\d+)*", vector):
            vector, features = "", tuple(int(f[1:]) for f in vector.split(","))
        return cls(layer=int(layer[1:]), vector=vector, alpha=parse_alpha(alpha, text),
                   seed=parse_int(seed, "seed", text), features=features, keep_error=err == "keep",
                   sae=opts.get("sae", ""), window=parse_window(opts, text))

    def format(self) -> str:
        extra = (["err=drop"] if not self.keep_error else []) + ([f"sae={self.sae}"] if self.sae else [])
        target = ",".join(f"F{f}" for f in self.features) if self.features else self.vector
        return (f"random-vector:L{self.layer}:~{target}@{format_alpha(self.alpha)}#{self.seed}"
                f"{format_options(self.window, extra)}")

    @classmethod
    def control_of(cls, steer, draw: int) -> RandomVectorSteer | None:
        """`random-vector:L16:~v@α#draw` for a vector, `random-vector:L16:~F345@α#draw` for added
        features (as many random features, same decoded push); mode=set has none."""
        if steer.mode != "add":
            return None
        return cls(steer.layer, steer.vector, steer.alpha, int(draw), features=steer.features,
                   keep_error=steer.keep_error, sae=steer.sae, window=steer.window)

    def matched(self) -> SaeSteer:
        """The vector steer this one is the control for."""
        return SaeSteer(self.layer, self.alpha, features=self.features, vector=self.vector,
                        keep_error=self.keep_error, sae=self.sae, window=self.window)

    def files(self) -> dict[str, list]:
        return self.matched().files()

    def validate(self, model) -> None:
        if not math.isfinite(self.alpha):
            raise SpecError(f"alpha {self.alpha} must be finite")
        self.hooks(model)

    def hooks(self, model, record: bool = False) -> list:
        import torch

        from core.sae.intervene import sae_hooks, steer_sae
        from core.sae.vector import load_vector, matched_random_vector

        sae = steer_sae(self)
        if self.features:
            from core.sae.saes import feature_range_check

            feature_range_check(sae, self.features)
            base = torch.zeros(sae.cfg.d_sae)
            base[list(self.features)] = 1.0  # a feature steer adds α to each: the vector it is
        else:
            base = load_vector(self.vector).v
            if base.shape[0] != sae.cfg.d_sae:
                raise ValueError(f"vector {self.vector!r} has {base.shape[0]} latents but SAE {sae.source} has {sae.cfg.d_sae}")
        v = matched_random_vector(base, sae.W_dec.detach(), self.seed)
        return sae_hooks(model, self.matched(), record=record, vector=v)

    def with_draw(self, draw: int) -> RandomVectorSteer:
        return replace(self, seed=int(draw))
