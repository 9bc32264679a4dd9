"""Neuron interventions at `{vlm,expert}.L{l}.mlp.act` (the input of down_proj).

clamp sets the chosen neurons to alpha (seed B, eq. 2); add adds alpha. Random steers resolve to
concrete neurons with a seeded draw, so a results row names exactly what was clamped.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np
import torch

from core.steering.spec import NeuronRef, NeuronSteer, RandomSteer, SpecError, Window


def validate(model, steer: NeuronSteer | RandomSteer) -> None:
    if not math.isfinite(steer.alpha):
        raise SpecError(f"alpha {steer.alpha} must be finite")
    if isinstance(steer, NeuronSteer):
        if not steer.neurons:
            raise SpecError("a neuron steer needs at least one neuron")
        for ref in steer.neurons:
            model.check_neuron(ref.module, ref.layer, ref.index)
    else:
        for layer in steer.layers or ():
            model.check_layer("vlm", layer)
        if steer.layer_range:
            a, b = steer.layer_range
            model.check_layer("vlm", a)
            model.check_layer("vlm", b)


def resolve_random(model, steer: RandomSteer) -> NeuronSteer:
    """The concrete neurons of a random steer: seeded, distinct, from the steerable VLM layers."""
    validate(model, steer)
    rng = np.random.default_rng(steer.seed)
    d_mlp = model.info.d_mlp
    if steer.layers:
        layers = list(steer.layers)
    else:
        lo, hi = steer.layer_range or (0, model.info.n_vlm_layers - 2)
        layers = list(rng.integers(lo, hi + 1, size=steer.count))
    chosen: set[tuple[int, int]] = set()
    refs = []
    for layer in layers:
        while True:
            idx = int(rng.integers(0, d_mlp))
            if (int(layer), idx) not in chosen:
                chosen.add((int(layer), idx))
                refs.append(NeuronRef(int(layer), idx))
                break
    return NeuronSteer("clamp", tuple(refs), steer.alpha, steer.window)


def neuron_hooks(model, steer: NeuronSteer | RandomSteer) -> list[tuple[str, callable]]:
    """One hook per steered layer; checks every index before anything runs."""
    if isinstance(steer, RandomSteer):
        steer = resolve_random(model, steer)
    validate(model, steer)
    for ref in steer.neurons:
        if ref.module == "vlm" and ref.layer == model.info.n_vlm_layers - 1:
            import warnings

            warnings.warn(f"{ref}: the last VLM layer's MLP never reaches the actions; this steer has no effect",
                          stacklevel=2)
    by_hook: dict[str, list[int]] = defaultdict(list)
    for ref in steer.neurons:
        by_hook[ref.hook_name].append(ref.index)
    return [(name, _edit(torch.tensor(sorted(set(idx))), steer.op, steer.alpha, steer.window))
            for name, idx in by_hook.items()]


def _edit(index: torch.Tensor, op: str, alpha: float, window: Window):
    def fn(act: torch.Tensor, ctx) -> torch.Tensor | None:
        if not window.active(ctx.step):
            return None
        if index.numel() and int(index.max()) >= act.shape[-1]:
            # Never write past the end of the activation (a published hook did, silently).
            raise IndexError(f"neuron {int(index.max())} out of range for {ctx.name}: valid 0..{act.shape[-1] - 1}")
        out = act.clone()
        if window.pos == "last" and ctx.pad_mask is not None:
            last = ctx.pad_mask.long().cumsum(1).argmax(1)  # index of the last valid token per batch row
            rows = torch.arange(act.shape[0])
            sel = out[rows, last][:, index]
            out[rows[:, None], last[:, None], index[None, :]] = alpha if op == "clamp" else sel + alpha
        elif window.pos == "last":
            out[..., -1, index] = alpha if op == "clamp" else out[..., -1, index] + alpha
        else:
            out[..., index] = alpha if op == "clamp" else out[..., index] + alpha
        return out

    return fn
