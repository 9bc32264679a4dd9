"""The steering spec: one string grammar shared by the CLI, the API, results files and the dashboard.

    spec      := steer (";" steer)*
    steer     := neuron | random | concept | prompt | sae | random-vector | dir | random-dir | target | "none"
    neuron    := ("clamp" | "add") ":" ref ("," ref)* "@" alpha options?
    ref       := ["expert."] "L" layer ":" index ["-"]   e.g. L25:1187, L25:1187-, expert.L3:40
                 "-" = the value vector's negative side: clamp sets it to -alpha, add adds -alpha
    random    := "random:" (count ["/L" a "-" b] | layers | "~" cluster) "@" alpha "#" seed options?
                 random:5@5#3 = 5 neurons drawn (seed 3) from the steerable VLM layers;
                 random:5/L21-26@5#3 = from layers 21..26 only;
                 random:L26,L23-,L25@5#3 = one neuron in each listed layer, with that sign
                 (matched to a cluster's layers and signs);
                 random:~fast/3@5#3 = the same, for the layers and signs of concept:fast/3 on the model
    concept   := "concept:" name "/" k ["/L" a "-" b] "@" alpha options?
                 concept:fast/3@10 = the top-3 signed 'fast' neurons of the steerable VLM layers,
                 each clamped to sign*10 (options: op=add to add instead)
    prompt    := 'prompt:"' text '"'                    text is prepended to the instruction
    sae       := "sae:L" layer ":" (features | "v=" vector) "@" alpha options?
                 features := "F" i ("," "F" i)*         e.g. sae:L16:F345@8
                 vector   := name or path               e.g. sae:L16:v=open_close@4
    random-vector := "random-vector:L" layer ":~" vector "@" alpha "#" seed options?
                 random-vector:L16:~open_close@4#3 = the matched random control for sae:L16:v=open_close@4:
                 v's values on as many other features (seed 3), scaled to the same decoded edit length;
                 random-vector:L16:~F345@8#3 = the same for sae:L16:F345@8 (one other feature)
    dir       := "dir:L" layer ":v=" direction "@" alpha options?     e.g. dir:L6:v=fast_slow@10[pos=text]
                 alpha times the saved residual direction's layer-l vector, added at vlm.L{l}.resid_pre
                 (options: pos=all|text|image|state|last, steps=a-b, at=resid_pre|resid_post)
    random-dir := "random-dir:L" layer ":~" direction "@" alpha "#" seed options?
                 its matched random control: a random direction of the same norm (cov=iso|resid)
    target    := "target:" ratio "(" steer ")" options?     (options: ref=mm/step, gain=g, max=m)
                 a controller that sets the inner steer's alpha once per chunk to reach ratio x the
                 chunk's unsteered twin (no ref), or ratio x a fixed ref
    options   := "[" key "=" value ("," key "=" value)* "]"
                 pos=all|last (token positions), steps=a-b (control steps a..b),
                 mode=add|set (sae features), err=keep|drop (sae reconstruction error), sae=path

Ranges are inclusive at both ends everywhere (L21-26, steps=0-20), like the CLI's --layers 21-28.
`parse_spec(format_spec(x)) == x` and `format_spec(parse_spec(s)) == s` for canonical strings
(canonical: no '+' on refs, options in the order above). Each kind lives in core/steering/kinds/.
"""

from __future__ import annotations

import core.steering.kinds  # noqa: F401  (registers the kinds)
from core.steering.grammar import NeuronRef, SpecError, Window, parse_ref, split_top
from core.steering.kinds.concept import ConceptSteer
from core.steering.kinds.neuron import NeuronSteer
from core.steering.kinds.prompt import PromptSteer
from core.steering.kinds.random import RandomSteer
from core.steering.kinds.random_vector import RandomVectorSteer
from core.steering.kinds.sae import SaeSteer
from core.steering.registry import Steer, steer_class

__all__ = ["as_steers", "matched_control", "matched_controls", "ConceptSteer", "NeuronRef", "NeuronSteer", "PromptSteer", "RandomSteer", "RandomVectorSteer", "SaeSteer", "SpecError",
           "Steer", "Window", "format_spec", "format_steer", "parse_ref", "parse_spec", "resolve_spec", "with_alpha"]


def _parse_one(text: str) -> Steer | None:
    if text == "none":
        return None
    word, sep, body = text.partition(":")
    cls = steer_class(word if sep else text, text)
    return cls.parse(word, body, text)


def parse_spec(spec: str | list[str] | tuple[str, ...] | None) -> list[Steer]:
    """Parse one spec string (steers joined by ';') or a list of them. Empty or 'none' -> []."""
    if spec is None:
        return []
    texts = [spec] if isinstance(spec, str) else list(spec)
    out: list[Steer] = []
    for t in texts:
        for part in split_top(t):
            steer = _parse_one(part)
            if steer is not None:
                out.append(steer)
    return out


def as_steers(steers: list[Steer] | tuple | str | None) -> list[Steer]:
    """The one normalisation of "a spec or a list of steers": a spec string (or None) is parsed, a
    sequence of steers is listed as it is."""
    return parse_spec(steers) if steers is None or isinstance(steers, str) else list(steers)


def format_steer(s: Steer) -> str:
    if not isinstance(s, Steer):
        raise TypeError(f"not a steer: {s!r}")
    return s.format()


def format_spec(steers: list[Steer]) -> str:
    return ";".join(format_steer(s) for s in steers) if steers else "none"


def with_alpha(steer: Steer, alpha: float) -> Steer:
    """The same steer at another alpha (prompts have none and come back unchanged)."""
    return steer.with_alpha(alpha)


def resolve_spec(model, steers: list[Steer] | str | None) -> str:
    """The canonical concrete spec on `model`: random draws and concept look-ups replaced by the
    signed neurons they name (what a results row's `resolved` column records)."""
    return format_spec([s.resolve(model) for s in as_steers(steers)])


def matched_control(steers: list[Steer] | str, draw: int = 0) -> str:
    """The spec's matched random control, draw `draw`: every steer that has one (`Steer.control`)
    replaced by it, the rest (a prompt) kept, so the control differs only in what is random."""
    steers = as_steers(steers)
    out, replaced = [], False
    for s in steers:
        c = s.control(draw)
        replaced = replaced or c is not None
        out.append(c if c is not None else s)
    if not replaced:
        kinds = "VLM neuron clamps and adds, concepts, SAE vectors and added SAE features, and residual directions"
        raise SpecError(f"{format_spec(list(steers))!r} has no matched random control: only {kinds} have one")
    return format_spec(out)


def matched_controls(steers: list[Steer] | str, n: int) -> list[str]:
    """Draws 0…n−1 of the matched random control (what `control_draws=n` runs); n = 0 → []."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise ValueError(f"control_draws={n!r} is invalid: expected an int >= 0")
    steers = as_steers(steers)
    return [matched_control(steers, d) for d in range(n)]
