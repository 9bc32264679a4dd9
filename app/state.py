"""The dashboard's steering state as plain data, always expressible as one spec string (the CLI's grammar).

No viser here: the controls write into a `SteeringState`, the worker reads `spec()`; tests check the
mapping without a browser.

What the widgets decompose: one mode (neuron clamp/add, SAE feature, SAE vector) with one α per
feature, a global multiplier, a step window and a prompt prefix. Every other steer a typed spec or a
list pick brings in (random draws, concepts, a neuron while in an SAE mode, an SAE steer with its own
options…) is kept whole in `extras`, each with its own α: any spec applies fully, never dropped.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from core.steering.spec import NeuronSteer, SaeSteer, Steer, Window, format_spec, parse_ref, parse_spec

MODES = ("neuron clamp", "neuron add", "SAE feature", "SAE vector")
_FEATURE = re.compile(r"^F?(\d+)$")


@dataclass
class SteeringState:
    mode: str = "neuron clamp"
    features: dict[str, float] = field(default_factory=dict)  # "L25:1187", "L25:1187-" or "F345" -> alpha (ordered)
    multiplier: float = 1.0  # global α multiplier
    layer: int = 16  # SAE layer (SAE modes)
    vector: str = ""  # SAE steering vector name (SAE vector mode)
    vector_alpha: float = 4.0
    sae: str = ""  # SAE name or dir (SAE modes); "" = the default SAE for the layer
    window: tuple[int, int] | None = None  # control steps a..b (inclusive); None = whole rollout
    pos: str = "all"
    prompt: str = ""  # prompt-steer prefix (the prompt baseline)
    extras: list[Steer] = field(default_factory=list)  # whole steers the mode widgets do not decompose
    enabled: bool = True  # False = the unsteered baseline

    @property
    def sae_mode(self) -> bool:
        return self.mode.startswith("SAE")

    def add_feature(self, ref: str, alpha: float = 5.0) -> str:
        """Add a neuron (`L25:1187`, `L25:1187-` = negative side) or SAE feature (`F345`/`345`); returns
        its key. A neuron in an SAE mode (or a feature in a neuron mode) joins `extras` as its own steer,
        so a pick from any list works whatever the mode."""
        ref = ref.strip()
        m = _FEATURE.match(ref)
        if self.sae_mode:
            if m:
                key = f"F{m.group(1)}"
                self.features.setdefault(key, float(alpha))
                return key
            try:
                steer = NeuronSteer("clamp", (parse_ref(ref),), float(alpha))
            except ValueError:
                raise ValueError(f"SAE feature {ref!r}: expected F<index> (e.g. F345) or a neuron "
                                 f"L<layer>:<index>[-]") from None
        else:
            if not m:
                key = str(parse_ref(ref))
                self.features.setdefault(key, float(alpha))
                return key
            steer = SaeSteer(self.layer, float(alpha), features=(int(m.group(1)),), sae=self.sae)
        key = steer.format()
        if key not in (s.format() for s in self.extras):
            self.extras.append(steer)
        return key

    def set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise ValueError(f"mode {mode!r}: expected one of {MODES}")
        if mode.startswith("SAE") != self.sae_mode:
            self.features.clear()  # neurons and SAE features do not mix
        self.mode = mode

    def steers(self) -> list[Steer]:
        win = Window(self.pos, self.window)
        out: list[Steer] = []
        if self.prompt:
            out += parse_spec(f'prompt:"{self.prompt}"')
        if not self.enabled:
            return out
        m = self.multiplier
        if self.mode in ("neuron clamp", "neuron add"):
            op = "clamp" if self.mode == "neuron clamp" else "add"
            out += [NeuronSteer(op, (parse_ref(k),), a * m, win) for k, a in self.features.items()]
        else:
            if self.mode == "SAE vector" and self.vector:
                out.append(SaeSteer(self.layer, self.vector_alpha * m, vector=self.vector, sae=self.sae, window=win))
            out += [SaeSteer(self.layer, a * m, features=(int(k[1:]),), sae=self.sae, window=win)
                    for k, a in self.features.items()]
        out += [s.scaled(m) for s in self.extras]
        return out

    def spec(self) -> str:
        return format_spec(self.steers())

    def intended_features(self) -> list[int]:
        """The SAE features this steering writes (core.sae.coactivation.intended_features, the rule
        `vlalens sae coact` uses too)."""
        from core.sae.coactivation import intended_features

        try:
            return intended_features(self.steers())
        except (FileNotFoundError, OSError, ValueError):
            return []  # an unknown vector fails loudly where it is applied, not here


def state_from_spec(spec: str) -> SteeringState:
    """The inverse: a typed spec → a state whose `spec()` means the same steering (same string for
    canonical one-steer-per-feature specs). The first neuron or SAE steer picks the mode; steers that do
    not fit it go to `extras` whole."""
    st = SteeringState(features={})
    moded = False
    for s in parse_spec(spec):
        if s.kind == "prompt":
            st.prompt += s.text
            continue
        fits = False
        if s.kind == "neuron":
            mode = "neuron clamp" if s.op == "clamp" else "neuron add"
            fits = not moded or (st.mode == mode and (st.window, st.pos) == (s.window.steps, s.window.pos))
            if fits:
                st.mode, st.window, st.pos = mode, s.window.steps, s.window.pos
                for r in s.neurons:
                    st.features[str(r)] = s.alpha
        elif s.kind == "sae" and s.mode == "add" and s.keep_error:
            mode = "SAE vector" if s.vector else "SAE feature"
            same = (st.layer, st.sae, st.window, st.pos) == (s.layer, s.sae, s.window.steps, s.window.pos)
            if not moded:
                fits = True
            elif st.sae_mode and same:
                fits = not s.vector or (st.mode == "SAE feature" and not st.vector) or not st.vector
            if fits:
                st.layer, st.sae, st.window, st.pos = s.layer, s.sae, s.window.steps, s.window.pos
                if s.vector:
                    st.mode, st.vector, st.vector_alpha = "SAE vector", s.vector, s.alpha
                else:
                    st.mode = st.mode if (moded and st.mode == "SAE vector") else mode
                    st.features.update({f"F{f}": s.alpha for f in s.features})
        if fits:
            moded = True
        else:
            st.extras.append(s)
    return st
