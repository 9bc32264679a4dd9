"""The one spelling of a hook point and of a neuron, with no torch import (a spec parses without it).

    hook_name("vlm", 25, "mlp.act") == "vlm.L25.mlp.act"
    str(NeuronRef(25, 1187, sign=-1)) == "L25:1187-"      the negative side of neuron 1187 of VLM layer 25
    NeuronRef.parse("expert.L3:12") == NeuronRef(3, 12, "expert")

Steering specs, attribution rows, concept search and the dashboard all write neurons this way.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

KINDS = ("resid_pre", "mlp.act", "resid_post")
_REF = re.compile(r"^(expert\.)?L(\d+):(\d+)([+-]?)$")


def hook_name(module: str, layer: int, kind: str) -> str:
    """The one spelling of a hook point: hook_name("vlm", 25, "mlp.act") == "vlm.L25.mlp.act"."""
    return f"{module}.L{layer}.{kind}"


def parse_hook_name(name: str) -> tuple[str, int, str]:
    module, _, rest = name.partition(".")
    layer, _, kind = rest.partition(".")
    if module not in ("vlm", "expert") or not layer.startswith("L") or not layer[1:].isdigit() or kind not in KINDS:
        raise ValueError(f"hook point {name!r}: expected vlm|expert.L<layer>.{'|'.join(KINDS)}")
    return module, int(layer[1:]), kind


@dataclass(frozen=True)
class NeuronRef:
    """One MLP neuron and the side of its value vector that is meant: sign -1 (written `L25:1187-`)
    is the negative side, so `clamp:…@α` sets it to -α and `add:` adds -α. Unsigned = +1."""

    layer: int
    index: int
    module: str = "vlm"  # "vlm" or "expert"
    sign: int = 1

    def __str__(self) -> str:
        prefix = "expert." if self.module == "expert" else ""
        return f"{prefix}L{self.layer}:{self.index}{'-' if self.sign < 0 else ''}"

    @property
    def unsigned(self) -> str:
        """The neuron without its side: "L25:1187"."""
        return str(NeuronRef(self.layer, self.index, self.module))

    @property
    def hook_name(self) -> str:
        return hook_name(self.module, self.layer, "mlp.act")

    @classmethod
    def parse(cls, text: str) -> NeuronRef:
        """"L25:1187-" -> NeuronRef(25, 1187, sign=-1); ValueError naming the expected form."""
        m = _REF.match(str(text).strip())
        if not m:
            raise ValueError(f"neuron {text!r}: expected L<layer>:<index>[-] or expert.L<layer>:<index>[-] "
                             f"(a trailing '-' = the negative side)")
        return cls(int(m.group(2)), int(m.group(3)), "expert" if m.group(1) else "vlm", -1 if m.group(4) == "-" else 1)
