"""`random-dir:` — the matched random control for a `dir:` steer: a random direction exactly as long as the
vector that steer adds (v_L at resid_pre_L, v_{L+1} at resid_post_L), added at the same point, positions and
steps, at the same α.

    random-dir:L6:~fast_slow@10#3              draw 3, isotropic Gaussian (cov=iso)
    random-dir:L6:~fast_slow@10#3[cov=resid]   drawn from the residual's own covariance (its top principal
                                               axes at that layer, stored in the direction file)

Draw d is seed d (`with_draw`: a sweep's `draws: 10` gives ten directions) and the same draw as row d of
`vlalens direction scan`'s random directions (core.analysis.directions.random_direction)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import ClassVar

from core.analysis.directions import COVS
from core.steering.grammar import (SpecError, Window, format_alpha, format_options, parse_alpha, parse_int,
                                   split_alpha, split_options, split_seed)
from core.steering.kinds.direction import (DirectionSteer, direction_hooks, parse_direction_options, parse_layer_target,
                                          validate_direction, vector_layer)
from core.steering.registry import Steer, register_steer


@register_steer
@dataclass(frozen=True)
class RandomDirectionSteer(Steer):
    layer: int
    direction: str  # the direction whose norm (and, for cov=resid, residual covariance) the draw copies
    alpha: float
    seed: int
    cov: str = "iso"
    at: str = "resid_pre"
    window: Window = field(default_factory=Window)

    kind: ClassVar[str] = "random_direction"
    words: ClassVar[tuple[str, ...]] = ("random-dir",)
    example: ClassVar[str] = "random-dir:L6:~fast_slow@10#0[pos=text]"
    drawable: ClassVar[bool] = True
    control_for: ClassVar[tuple[str, ...]] = ("direction",)

    @classmethod
    def parse(cls, word: str, body: str, text: str) -> RandomDirectionSteer:
        body, opts = split_options(body, text, {"pos", "steps", "at", "cov"})
        head, tail = split_alpha(body, text)
        alpha, seed = split_seed(tail, text, cls.example)
        layer, name = parse_layer_target(head, text, "~", cls.example)
        cov = opts.get("cov", "iso")
        if cov not in COVS:
            raise SpecError(f"cov={cov!r} in {text!r}: expected one of {', '.join(COVS)}")
        window, at = parse_direction_options(opts, text)
        return cls(layer, name, parse_alpha(alpha, text), parse_int(seed, "seed", text), cov, at, window)

    def format(self) -> str:
        extra = ([f"at={self.at}"] if self.at != "resid_pre" else []) + ([f"cov={self.cov}"] if self.cov != "iso" else [])
        return (f"random-dir:L{self.layer}:~{self.direction}@{format_alpha(self.alpha)}#{self.seed}"
                f"{format_options(self.window, extra)}")

    @classmethod
    def control_of(cls, steer: DirectionSteer, draw: int) -> RandomDirectionSteer:
        """`random-dir:L{l}:~v@α#draw`: an isotropic random direction of v's norm, same layer, point, positions."""
        return cls(steer.layer, steer.direction, steer.alpha, int(draw), at=steer.at, window=steer.window)

    def matched(self) -> DirectionSteer:
        """The direction steer this one is the control for."""
        return DirectionSteer(self.layer, self.direction, self.alpha, self.at, self.window)

    def vector(self, model):
        from core.analysis.directions import cached_direction, check_fits, random_direction

        d = cached_direction(self.direction)
        l = vector_layer(self, d)
        check_fits(d, model, l)
        return random_direction(d, l, self.seed, self.cov)

    def files(self) -> dict[str, list]:
        return self.matched().files()

    def validate(self, model) -> None:
        validate_direction(self, model)

    def hooks(self, model, record: bool = False) -> list:
        return direction_hooks(self, model)

    def with_draw(self, draw: int) -> RandomDirectionSteer:
        return replace(self, seed=int(draw))
