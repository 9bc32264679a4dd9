"""`dir:` — add α·v to one VLM layer's residual, v a saved residual direction (core/analysis/directions.py).

    dir:L6:v=fast_slow@10               α·v_6 added at vlm.L6.resid_pre, at every valid prefix token
    dir:L1:v=fast_slow@-5[pos=text]     at the instruction's tokens only (pos=all|text|image|state|last)
    dir:L6:v=fast_slow@10[steps=0-40,at=resid_post]   control steps 0..40, at the layer's output instead

v is the file's vector for the residual the edit lands in (a direction file holds one per layer, built at
resid_pre and each at the size of the contrast it was built from, so α = 1 is about one prompt difference):
v_L at resid_pre_L, and v_{L+1} at resid_post_L, which is resid_pre_{L+1}. The positions come from the model's
prefix_layout(), not from a fixed token count. α = 0 leaves every activation untouched. Its matched random
control is `random-dir:` (same layer, positions, point and norm)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import ClassVar

from core.steering.grammar import (SpecError, Window, format_alpha, format_options, parse_alpha, parse_range,
                                   split_alpha, split_options)
from core.steering.registry import Steer, register_steer

POSITIONS = ("all", "text", "image", "state", "last")
POINTS = ("resid_pre", "resid_post")


def parse_direction_options(opts: dict[str, str], text: str) -> tuple[Window, str]:
    pos = opts.get("pos", "all")
    if pos not in POSITIONS:
        raise SpecError(f"pos={pos!r} in {text!r}: expected one of {', '.join(POSITIONS)}")
    at = opts.get("at", "resid_pre")
    if at not in POINTS:
        raise SpecError(f"at={at!r} in {text!r}: expected one of {', '.join(POINTS)}")
    steps = parse_range(opts["steps"], "steps", text) if "steps" in opts else None
    return Window(pos, steps), at


def parse_layer_target(head: str, text: str, marker: str, example: str) -> tuple[int, str]:
    m = re.fullmatch(rf"L(\d+):{re.escape(marker)}(.+)", head)
    if not m:
        raise SpecError(f"{text!r}: expected e.g. {example}")
    return int(m.group(1)), m.group(2)


def direction_edit(model, edit, window: Window):
    """fn(act, ctx): act + edit at the window's positions and steps; None (untouched) when edit is zero."""
    from core.analysis.directions import position_mask

    zero = not bool(edit.abs().sum())

    def fn(act, ctx):
        if zero or not window.active(ctx.step):
            return None
        mask = position_mask(model, window.pos, act.shape[1], ctx.pad_mask)
        if not bool(mask.any()):  # e.g. pos=text in a one-token decoding pass
            return None
        return act + mask[..., None].to(act.dtype) * edit.to(act.dtype).to(act.device)

    return fn


@register_steer
@dataclass(frozen=True)
class DirectionSteer(Steer):
    layer: int
    direction: str  # a direction name (assets/directions, the user dir) or a .safetensors path
    alpha: float
    at: str = "resid_pre"
    window: Window = field(default_factory=Window)

    kind: ClassVar[str] = "direction"
    words: ClassVar[tuple[str, ...]] = ("dir",)
    example: ClassVar[str] = "dir:L6:v=fast_slow@10[pos=text]"

    @classmethod
    def parse(cls, word: str, body: str, text: str) -> DirectionSteer:
        body, opts = split_options(body, text, {"pos", "steps", "at"})
        head, alpha = split_alpha(body, text)
        layer, name = parse_layer_target(head, text, "v=", cls.example)
        window, at = parse_direction_options(opts, text)
        return cls(layer, name, parse_alpha(alpha, text), at, window)

    def format(self) -> str:
        extra = [f"at={self.at}"] if self.at != "resid_pre" else []
        return f"dir:L{self.layer}:v={self.direction}@{format_alpha(self.alpha)}{format_options(self.window, extra)}"

    def vector(self, model):
        from core.analysis.directions import cached_direction, check_fits

        d = cached_direction(self.direction)
        return check_fits(d, model, vector_layer(self, d))

    def files(self) -> dict[str, list]:
        from core.analysis.directions import resolve_direction

        return {"vector": [resolve_direction(self.direction)]}

    def validate(self, model) -> None:
        validate_direction(self, model)

    def hooks(self, model, record: bool = False) -> list:
        return direction_hooks(self, model)


def vector_layer(steer, d) -> int:
    """The layer of direction `d` whose vector a direction-shaped steer adds: its own at resid_pre, the next
    one at resid_post (resid_post_L is resid_pre_{L+1}, where v_{L+1} was built)."""
    if steer.at == "resid_pre":
        return steer.layer
    l = steer.layer + 1
    try:
        d.vector(l)
    except ValueError as e:
        raise SpecError(f"at=resid_post of layer {steer.layer} adds v_{l} (resid_post_{steer.layer} is "
                        f"resid_pre_{l}): {e}") from None
    return l


def validate_direction(steer, model):
    """A direction-shaped steer (this kind or its random control: alpha, layer, at, window, vector(model)):
    raises on a bad one, else returns its vector."""
    if not math.isfinite(steer.alpha):
        raise SpecError(f"alpha {steer.alpha} must be finite")
    return steer.vector(model)


def direction_hooks(steer, model) -> list:
    """The one hook of a direction-shaped steer: α·v added at its layer's hook point and positions."""
    from core.models.hooks import hook_name

    edit = steer.alpha * validate_direction(steer, model).float()
    return [(hook_name("vlm", steer.layer, steer.at), direction_edit(model, edit, steer.window))]
