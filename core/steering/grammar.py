"""The pieces of the spec grammar that several steer kinds share: neuron references, alphas, ranges,
`[key=value]` options and the step/position window. One range convention everywhere: `a-b` is
inclusive at both ends (layers `L21-26` = 21..26, `steps=0-20` = control steps 0..20, like the
CLI's `--layers 21-28`)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from core.models.names import NeuronRef  # noqa: F401  (the one spelling of a neuron; specs use it)


class SpecError(ValueError):
    """A steering spec that does not parse or names impossible values."""


@dataclass(frozen=True)
class Window:
    """Where a steer applies: token positions and an inclusive range of control steps."""

    pos: str = "all"
    steps: tuple[int, int] | None = None  # (a, b): steps a..b, both included

    def active(self, step: int | None) -> bool:
        if self.steps is None or step is None:
            return True
        return self.steps[0] <= step <= self.steps[1]


_LAYER = re.compile(r"^L?(\d+)([+-]?)$")
_OPTS = re.compile(r"^(.*?)\[([^\[\]]*)\]$")


def format_alpha(alpha: float) -> str:
    return str(int(alpha)) if float(alpha).is_integer() and abs(alpha) < 1e15 else repr(float(alpha))


def parse_alpha(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise SpecError(f"alpha {text!r} in {where!r} is not a number") from None
    if not math.isfinite(value):
        raise SpecError(f"alpha {text!r} in {where!r} must be finite")
    return value


def parse_int(text: str, what: str, where: str) -> int:
    if not re.fullmatch(r"\d+", text):
        raise SpecError(f"{what} {text!r} in {where!r} must be a non-negative integer")
    return int(text)


def parse_range(text: str, what: str, where: str) -> tuple[int, int]:
    """'a-b' -> (a, b), inclusive, a <= b."""
    m = re.fullmatch(r"(\d+)-(\d+)", text)
    if not m or int(m.group(1)) > int(m.group(2)):
        raise SpecError(f"{what} {text!r} in {where!r}: expected a-b with a <= b (inclusive: a..b)")
    return int(m.group(1)), int(m.group(2))


def parse_ref(text: str, where: str | None = None) -> NeuronRef:
    try:
        return NeuronRef.parse(text)
    except ValueError:
        raise SpecError(f"neuron {text!r} in {where or text!r}: expected L<layer>:<index>[-] or "
                        f"expert.L<layer>:<index>[-] (a trailing '-' = the negative side)") from None


def parse_signed_layer(text: str, where: str) -> tuple[int, int]:
    """'L25-' -> (25, -1); 'L25' or '25' -> (25, 1)."""
    m = _LAYER.match(text.strip())
    if not m:
        raise SpecError(f"layer {text!r} in {where!r}: expected L<layer> or L<layer>- (negative side)")
    return int(m.group(1)), -1 if m.group(2) == "-" else 1


def split_top(spec: str) -> list[str]:
    """Split on ';' outside double quotes."""
    parts, buf, quoted = [], [], False
    for ch in spec:
        if ch == '"':
            quoted = not quoted
        if ch == ";" and not quoted:
            parts.append("".join(buf))
            buf = []
        else:
            buf.append(ch)
    if quoted:
        raise SpecError(f"unterminated quote in steering spec {spec!r}")
    parts.append("".join(buf))
    return [p.strip() for p in parts if p.strip()]


def split_options(body: str, where: str, allowed: set[str]) -> tuple[str, dict[str, str]]:
    """'head[k=v,…]' -> ('head', {k: v}); unknown keys fail naming the allowed ones."""
    m = _OPTS.match(body)
    if not m:
        return body, {}
    opts = {}
    for item in m.group(2).split(","):
        key, sep, value = item.partition("=")
        if not sep or key.strip() not in allowed:
            raise SpecError(f"option {item!r} in {where!r}: expected one of {sorted(allowed)} as key=value")
        opts[key.strip()] = value.strip()
    return m.group(1), opts


def parse_window(opts: dict[str, str], where: str) -> Window:
    pos = opts.get("pos", "all")
    if pos not in ("all", "last"):
        raise SpecError(f"pos={pos!r} in {where!r}: expected 'all' or 'last'")
    steps = parse_range(opts["steps"], "steps", where) if "steps" in opts else None
    return Window(pos, steps)


def split_alpha(body: str, where: str) -> tuple[str, str]:
    head, sep, alpha = body.rpartition("@")
    if not sep or not head:
        raise SpecError(f"{where!r} needs '@alpha', e.g. clamp:L25:1187@5")
    return head, alpha


def split_seed(tail: str, where: str, example: str) -> tuple[str, str]:
    """'α#seed' (what follows the '@' of a random control) -> (α text, seed text)."""
    alpha, sep, seed = tail.partition("#")
    if not sep:
        raise SpecError(f"{where!r} needs '#seed', e.g. {example}")
    return alpha, seed


def format_options(window: Window, extra: list[str] = ()) -> str:
    items = []
    if window.pos != "all":
        items.append(f"pos={window.pos}")
    if window.steps is not None:
        items.append(f"steps={window.steps[0]}-{window.steps[1]}")
    items.extend(extra)
    return f"[{','.join(items)}]" if items else ""
