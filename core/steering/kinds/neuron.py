"""`clamp:` / `add:` — MLP neurons at `{vlm,expert}.L{l}.mlp.act` (the input of down_proj).

clamp sets each chosen neuron to sign·α (seed B, eq. 2); add adds sign·α. The sign is the
neuron's own (`L25:1187-` = its value vector's negative side), so a concept neuron found on the
(−) side is written with the concept's direction."""

from __future__ import annotations

import math
import warnings
from collections import defaultdict
from dataclasses import dataclass, field
from typing import ClassVar

import torch

from core.steering.grammar import (NeuronRef, SpecError, Window, format_alpha, format_options, parse_alpha,
                                   parse_ref, parse_window, split_alpha, split_options)
from core.steering.registry import Steer, register_steer


@register_steer
@dataclass(frozen=True)
class NeuronSteer(Steer):
    op: str  # "clamp" (set to sign·alpha) or "add" (add sign·alpha)
    neurons: tuple[NeuronRef, ...]
    alpha: float
    window: Window = field(default_factory=Window)

    kind: ClassVar[str] = "neuron"
    words: ClassVar[tuple[str, ...]] = ("clamp", "add")
    example: ClassVar[str] = "clamp:L25:1187-,L27:188-@10"

    @classmethod
    def parse(cls, word: str, body: str, text: str) -> NeuronSteer:
        body, opts = split_options(body, text, {"pos", "steps"})
        head, alpha = split_alpha(body, text)
        refs = tuple(parse_ref(r, text) for r in head.split(","))
        return cls(word, refs, parse_alpha(alpha, text), parse_window(opts, text))

    def format(self) -> str:
        refs = ",".join(str(r) for r in self.neurons)
        return f"{self.op}:{refs}@{format_alpha(self.alpha)}{format_options(self.window)}"

    def validate(self, model) -> None:
        if not math.isfinite(self.alpha):
            raise SpecError(f"alpha {self.alpha} must be finite")
        if not self.neurons:
            raise SpecError("a neuron steer needs at least one neuron")
        signs: dict[tuple, int] = {}
        for ref in self.neurons:
            model.check_neuron(ref.module, ref.layer, ref.index)
            key = (ref.module, ref.layer, ref.index)
            if signs.setdefault(key, ref.sign) != ref.sign:
                raise SpecError(f"{self.format()!r}: neuron {ref.module}.L{ref.layer}:{ref.index} is listed with both signs")

    def hooks(self, model, record: bool = False) -> list:
        """One hook per steered layer; every index is checked before anything runs."""
        self.validate(model)
        for ref in self.neurons:
            if ref.module == "vlm" and ref.layer not in model.info.steerable_vlm_layers:
                warnings.warn(f"{ref}: the last VLM layer's MLP never reaches the actions; this steer has no effect",
                              stacklevel=3)
        by_hook: dict[str, dict[int, int]] = defaultdict(dict)
        for ref in self.neurons:
            by_hook[ref.hook_name][ref.index] = ref.sign
        out = []
        for name, signs in by_hook.items():
            idx = sorted(signs)
            value = torch.tensor([signs[i] * self.alpha for i in idx])
            out.append((name, _edit(torch.tensor(idx), value, self.op, self.window)))
        return out


def _edit(index: torch.Tensor, value: torch.Tensor, op: str, window: Window):
    """fn(act, ctx): act[..., index] = value (clamp) or += value (add), at all or the last valid token."""
    from core.models.hooks import last_token_index

    def fn(act: torch.Tensor, ctx) -> torch.Tensor | None:
        if not window.active(ctx.step):
            return None
        if index.numel() and int(index.max()) >= act.shape[-1]:
            # Never write past the end of the activation (a published hook did, silently).
            raise IndexError(f"neuron {int(index.max())} out of range for {ctx.name}: valid 0..{act.shape[-1] - 1}")
        out = act.clone()
        v = value.to(act.dtype).to(act.device)
        if window.pos == "last" and ctx.pad_mask is not None:
            last = last_token_index(ctx.pad_mask)
            rows = torch.arange(act.shape[0])
            sel = out[rows, last][:, index]
            out[rows[:, None], last[:, None], index[None, :]] = v if op == "clamp" else sel + v
        elif window.pos == "last":
            out[..., -1, index] = v if op == "clamp" else out[..., -1, index] + v
        else:
            out[..., index] = v if op == "clamp" else out[..., index] + v
        return out

    return fn
