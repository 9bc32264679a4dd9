"""The dashboard's steering state as plain data, always expressible as one spec string (the CLI's grammar).

No viser here: the controls write into a `SteeringState`, the worker reads `spec()`; tests check the
mapping without a browser.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from core.steering.spec import (NeuronSteer, PromptSteer, SaeSteer, Window, format_spec, parse_ref, parse_spec)

MODES = ("neuron clamp", "neuron add", "SAE feature", "SAE vector")
_FEATURE = re.compile(r"^F?(\d+)$")


@dataclass
class SteeringState:
    mode: str = "neuron clamp"
    features: dict[str, float] = field(default_factory=dict)  # "L25:1187" or "F345" -> alpha (ordered)
    multiplier: float = 1.0  # global α multiplier
    layer: int = 16  # SAE layer (SAE modes)
    vector: str = ""  # SAE steering vector name (SAE vector mode)
    vector_alpha: float = 4.0
    window: tuple[int, int] | None = None  # control steps a..b-1; None = whole rollout
    pos: str = "all"
    prompt: str = ""  # prompt-steer prefix (the prompt baseline)
    enabled: bool = True  # False = the unsteered baseline

    def add_feature(self, ref: str, alpha: float = 5.0) -> str:
        """Add a neuron (`L25:1187`) or SAE feature (`F345`/`345`); returns its canonical key."""
        ref = ref.strip()
        if self.mode.startswith("SAE"):
            m = _FEATURE.match(ref)
            if not m:
                raise ValueError(f"SAE feature {ref!r}: expected F<index>, e.g. F345")
            key = f"F{m.group(1)}"
        else:
            key = str(parse_ref(ref))  # SpecError (a ValueError) naming the bad text
        self.features.setdefault(key, float(alpha))
        return key

    def set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise ValueError(f"mode {mode!r}: expected one of {MODES}")
        if mode.startswith("SAE") != self.mode.startswith("SAE"):
            self.features.clear()  # neurons and SAE features do not mix
        self.mode = mode

    def steers(self) -> list:
        win = Window(self.pos, self.window)
        out = []
        if self.prompt:
            out.append(PromptSteer(self.prompt))
        if not self.enabled:
            return out
        m = self.multiplier
        if self.mode in ("neuron clamp", "neuron add"):
            op = "clamp" if self.mode == "neuron clamp" else "add"
            out += [NeuronSteer(op, (parse_ref(k),), a * m, win) for k, a in self.features.items()]
        elif self.mode == "SAE feature":
            out += [SaeSteer(self.layer, a * m, features=(int(k[1:]),), window=win) for k, a in self.features.items()]
        elif self.mode == "SAE vector" and self.vector:
            out.append(SaeSteer(self.layer, self.vector_alpha * m, vector=self.vector, window=win))
        return out

    def spec(self) -> str:
        return format_spec(self.steers())

    def intended_features(self) -> list[int]:
        return [int(k[1:]) for k in self.features if k.startswith("F")]


def state_from_spec(spec: str) -> SteeringState:
    """The inverse for the steers the UI can show (used to load a typed spec into the controls)."""
    st = SteeringState(features={})
    for s in parse_spec(spec):
        if isinstance(s, PromptSteer):
            st.prompt += s.text
        elif isinstance(s, NeuronSteer):
            st.mode = "neuron clamp" if s.op == "clamp" else "neuron add"
            st.window, st.pos = s.window.steps, s.window.pos
            for r in s.neurons:
                st.features[str(r)] = s.alpha
        elif isinstance(s, SaeSteer):
            st.layer, st.window, st.pos = s.layer, s.window.steps, s.window.pos
            if s.vector:
                st.mode, st.vector, st.vector_alpha = "SAE vector", s.vector, s.alpha
            else:
                st.mode = "SAE feature"
                st.features.update({f"F{f}": s.alpha for f in s.features})
        else:
            raise ValueError(f"{spec!r}: the dashboard shows neuron, SAE and prompt steers, not {type(s).__name__}")
    return st
