"""The steering spec: one string grammar shared by the CLI, the API, results files and the dashboard.

    spec      := steer (";" steer)*
    steer     := neuron | random | prompt | sae | "none"
    neuron    := ("clamp" | "add") ":" ref ("," ref)* "@" alpha options?
    ref       := ["expert."] "L" layer ":" index          e.g. L25:1187, expert.L3:40
    random    := "random:" count ["/L" a "-" b] "@" alpha "#" seed options?
                 random:5@5#3 = 5 neurons drawn (seed 3) from the steerable VLM layers;
                 random:5/L21-26@5#3 = from layers 21..26 only;
                 random:L26,L23,L25@5#3 = one neuron in each listed layer (matched to a cluster)
    prompt    := 'prompt:"' text '"'                    text is prepended to the instruction
    sae       := "sae:L" layer ":" (features | "v=" vector) "@" alpha options?
                 features := "F" i ("," "F" i)*         e.g. sae:L16:F345@8
                 vector   := name or path               e.g. sae:L16:v=open_close@4
    options   := "[" key "=" value ("," key "=" value)* "]"
                 pos=all|last (token positions), steps=a-b (control steps a..b-1),
                 mode=add|set (sae features), err=keep|drop (sae reconstruction error), sae=path

`parse_spec(format_spec(x)) == x` and `format_spec(parse_spec(s)) == s` for canonical strings.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field


class SpecError(ValueError):
    """A steering spec that does not parse or names impossible values."""


@dataclass(frozen=True)
class NeuronRef:
    layer: int
    index: int
    module: str = "vlm"  # "vlm" or "expert"

    def __str__(self) -> str:
        prefix = "expert." if self.module == "expert" else ""
        return f"{prefix}L{self.layer}:{self.index}"

    @property
    def hook_name(self) -> str:
        return f"{self.module}.L{self.layer}.mlp.act"


@dataclass(frozen=True)
class Window:
    """Where a steer applies: token positions and a half-open range of control steps."""

    pos: str = "all"
    steps: tuple[int, int] | None = None

    def active(self, step: int | None) -> bool:
        if self.steps is None or step is None:
            return True
        return self.steps[0] <= step < self.steps[1]


@dataclass(frozen=True)
class NeuronSteer:
    op: str  # "clamp" (set to alpha) or "add" (add alpha)
    neurons: tuple[NeuronRef, ...]
    alpha: float
    window: Window = field(default_factory=Window)


@dataclass(frozen=True)
class RandomSteer:
    """Random neurons clamped to alpha: the matched control for a concept cluster."""

    alpha: float
    seed: int
    count: int = 0
    layer_range: tuple[int, int] | None = None
    layers: tuple[int, ...] = ()  # one neuron per entry: same count per layer as a cluster
    window: Window = field(default_factory=Window)


@dataclass(frozen=True)
class PromptSteer:
    text: str


@dataclass(frozen=True)
class SaeSteer:
    layer: int
    alpha: float
    features: tuple[int, ...] = ()
    vector: str = ""
    mode: str = "add"  # add alpha (features or alpha*v) or set the features to alpha
    keep_error: bool = True  # R' = R + dec(z') - dec(z): alpha = 0 is exactly the unsteered model
    sae: str = ""  # SAE directory; empty = the model's default SAE for this layer
    window: Window = field(default_factory=Window)


Steer = NeuronSteer | RandomSteer | PromptSteer | SaeSteer

_REF = re.compile(r"^(expert\.)?L(\d+):(\d+)$")
_OPTS = re.compile(r"^(.*?)\[([^\[\]]*)\]$")


def format_alpha(alpha: float) -> str:
    return str(int(alpha)) if float(alpha).is_integer() and abs(alpha) < 1e15 else repr(float(alpha))


def _alpha(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise SpecError(f"alpha {text!r} in {where!r} is not a number") from None
    if not math.isfinite(value):
        raise SpecError(f"alpha {text!r} in {where!r} must be finite")
    return value


def _int(text: str, what: str, where: str) -> int:
    if not re.fullmatch(r"\d+", text):
        raise SpecError(f"{what} {text!r} in {where!r} must be a non-negative integer")
    return int(text)


def _split_top(spec: str) -> list[str]:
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


def _options(body: str, where: str, allowed: set[str]) -> tuple[str, dict[str, str]]:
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


def _window(opts: dict[str, str], where: str) -> Window:
    pos = opts.get("pos", "all")
    if pos not in ("all", "last"):
        raise SpecError(f"pos={pos!r} in {where!r}: expected 'all' or 'last'")
    steps = None
    if "steps" in opts:
        m = re.fullmatch(r"(\d+)-(\d+)", opts["steps"])
        if not m or int(m.group(1)) >= int(m.group(2)):
            raise SpecError(f"steps={opts['steps']!r} in {where!r}: expected a-b with a < b (control steps a..b-1)")
        steps = (int(m.group(1)), int(m.group(2)))
    return Window(pos, steps)


def _alpha_part(body: str, where: str) -> tuple[str, str]:
    head, sep, alpha = body.rpartition("@")
    if not sep or not head:
        raise SpecError(f"{where!r} needs '@alpha', e.g. clamp:L25:1187@5")
    return head, alpha


def parse_ref(text: str, where: str | None = None) -> NeuronRef:
    m = _REF.match(text.strip())
    if not m:
        raise SpecError(f"neuron {text!r} in {where or text!r}: expected L<layer>:<index> or expert.L<layer>:<index>")
    return NeuronRef(int(m.group(2)), int(m.group(3)), "expert" if m.group(1) else "vlm")


def _parse_one(text: str) -> Steer | None:
    kind, sep, body = text.partition(":")
    if text == "none":
        return None
    if not sep:
        raise SpecError(f"steer {text!r}: expected kind:..., kind one of clamp, add, random, prompt, sae, none")
    if kind == "prompt":
        if len(body) < 2 or body[0] != '"' or body[-1] != '"':
            raise SpecError(f'{text!r}: prompt text must be in double quotes, e.g. prompt:"move fast, "')
        return PromptSteer(body[1:-1])
    if kind in ("clamp", "add"):
        body, opts = _options(body, text, {"pos", "steps"})
        head, alpha = _alpha_part(body, text)
        refs = tuple(parse_ref(r, text) for r in head.split(","))
        return NeuronSteer(kind, refs, _alpha(alpha, text), _window(opts, text))
    if kind == "random":
        body, opts = _options(body, text, {"pos", "steps"})
        head, tail = _alpha_part(body, text)
        alpha, sep, seed = tail.partition("#")
        if not sep:
            raise SpecError(f"{text!r} needs '#seed', e.g. random:5@5#0")
        common = dict(alpha=_alpha(alpha, text), seed=_int(seed, "seed", text), window=_window(opts, text))
        if head.startswith("L"):
            layers = tuple(_int(x.strip()[1:], "layer", text) if x.strip().startswith("L") else
                           _int(x.strip(), "layer", text) for x in head.split(","))
            return RandomSteer(layers=layers, **common)
        count, sep, rng = head.partition("/")
        layer_range = None
        if sep:
            m = re.fullmatch(r"L(\d+)-(\d+)", rng)
            if not m or int(m.group(1)) > int(m.group(2)):
                raise SpecError(f"layer range {rng!r} in {text!r}: expected L<a>-<b> with a <= b")
            layer_range = (int(m.group(1)), int(m.group(2)))
        n = _int(count, "count", text)
        if n < 1:
            raise SpecError(f"count {n} in {text!r} must be at least 1")
        return RandomSteer(count=n, layer_range=layer_range, **common)
    if kind == "sae":
        body, opts = _options(body, text, {"pos", "steps", "mode", "err", "sae"})
        head, alpha = _alpha_part(body, text)
        m = re.fullmatch(r"L(\d+):(.+)", head)
        if not m:
            raise SpecError(f"{text!r}: expected sae:L<layer>:F<i>[,F<j>...]@alpha or sae:L<layer>:v=<vector>@alpha")
        layer, target = int(m.group(1)), m.group(2)
        mode = opts.get("mode", "add")
        if mode not in ("add", "set"):
            raise SpecError(f"mode={mode!r} in {text!r}: expected 'add' or 'set'")
        err = opts.get("err", "keep")
        if err not in ("keep", "drop"):
            raise SpecError(f"err={err!r} in {text!r}: expected 'keep' or 'drop'")
        common = dict(layer=layer, alpha=_alpha(alpha, text), mode=mode, keep_error=err == "keep",
                      sae=opts.get("sae", ""), window=_window(opts, text))
        if target.startswith("v="):
            if mode == "set":
                raise SpecError(f"{text!r}: mode=set applies to features, not to a steering vector")
            return SaeSteer(vector=target[2:], **common)
        feats = []
        for f in target.split(","):
            if not re.fullmatch(r"F\d+", f.strip()):
                raise SpecError(f"feature {f!r} in {text!r}: expected F<index>, e.g. F345")
            feats.append(int(f.strip()[1:]))
        return SaeSteer(features=tuple(feats), **common)
    raise SpecError(f"steer kind {kind!r} in {text!r}: expected one of clamp, add, random, prompt, sae, none")


def parse_spec(spec: str | list[str] | tuple[str, ...] | None) -> list[Steer]:
    """Parse one spec string (steers joined by ';') or a list of them. Empty or 'none' -> []."""
    if spec is None:
        return []
    texts = [spec] if isinstance(spec, str) else list(spec)
    out: list[Steer] = []
    for t in texts:
        for part in _split_top(t):
            steer = _parse_one(part)
            if steer is not None:
                out.append(steer)
    return out


def _format_opts(window: Window, extra: list[str] = ()) -> str:
    items = []
    if window.pos != "all":
        items.append(f"pos={window.pos}")
    if window.steps is not None:
        items.append(f"steps={window.steps[0]}-{window.steps[1]}")
    items.extend(extra)
    return f"[{','.join(items)}]" if items else ""


def format_steer(s: Steer) -> str:
    if isinstance(s, PromptSteer):
        return f'prompt:"{s.text}"'
    if isinstance(s, NeuronSteer):
        refs = ",".join(str(r) for r in s.neurons)
        return f"{s.op}:{refs}@{format_alpha(s.alpha)}{_format_opts(s.window)}"
    if isinstance(s, RandomSteer):
        if s.layers:
            head = ",".join(f"L{l}" for l in s.layers)
        else:
            head = str(s.count) + (f"/L{s.layer_range[0]}-{s.layer_range[1]}" if s.layer_range else "")
        return f"random:{head}@{format_alpha(s.alpha)}#{s.seed}{_format_opts(s.window)}"
    if isinstance(s, SaeSteer):
        target = f"v={s.vector}" if s.vector else ",".join(f"F{f}" for f in s.features)
        extra = [f"mode={s.mode}"] if s.mode != "add" else []
        extra += ["err=drop"] if not s.keep_error else []
        extra += [f"sae={s.sae}"] if s.sae else []
        return f"sae:L{s.layer}:{target}@{format_alpha(s.alpha)}{_format_opts(s.window, extra)}"
    raise TypeError(f"not a steer: {s!r}")


def format_spec(steers: list[Steer]) -> str:
    return ";".join(format_steer(s) for s in steers) if steers else "none"


def with_alpha(steer: Steer, alpha: float) -> Steer:
    """The same steer at another alpha (prompts have none and come back unchanged)."""
    from dataclasses import replace

    return steer if isinstance(steer, PromptSteer) else replace(steer, alpha=float(alpha))
