"""The model contract every policy adapter implements, and the hook machinery they share.

Hook points (l = layer index), TransformerLens style:
    vlm.L{l}.resid_pre    residual stream entering VLM layer l        [B, T_prefix, d_model]
    vlm.L{l}.mlp.act      input of down_proj: the FFN "neurons"        [B, T_prefix, d_mlp]
    vlm.L{l}.resid_post   residual stream leaving VLM layer l          [B, T_prefix, d_model]
    expert.L{l}.…         the same three in the action expert          [B, chunk, d_expert…]

A hook function is `fn(act, ctx) -> Tensor | None`; a returned tensor replaces the activation.
Hooks are added in a `with model.hooks([...])` block and always removed, even on error.

`VLAModel` is what every adapter offers — HookedVLA (core/models/smolvla/model.py) and LlamaVLA
(core/models/llama_vla) — and all that core/, app/ and the CLI call on a model; `HookRegistry` is
the bookkeeping they share (names, range checks, temporary hooks, caches, counts, stop events).
"""

from __future__ import annotations

from collections import defaultdict
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Callable, ContextManager, Iterable, Protocol, runtime_checkable

import numpy as np
import torch

from core.models.weights import LanguageWeights

from core.models.names import KINDS, hook_name, parse_hook_name  # noqa: F401  (the contract's names)


@dataclass
class HookContext:
    name: str
    module: str  # "vlm" or "expert"
    layer: int
    kind: str
    step: int | None  # the control step whose action chunk is being computed
    pad_mask: torch.Tensor | None  # [B, T] valid prefix tokens (vlm points); None for the expert


class RolloutStopped(Exception):
    """Raised inside the policy's forward pass once the `interruptible` stop event is set."""


HookFn = Callable[[torch.Tensor, HookContext], "torch.Tensor | None"]


class HookRegistry:
    """Temporary named hooks, TransformerLens style, and the bookkeeping every adapter shares.

    A subclass calls `_init_hooks(layers)` with {"vlm": [decoder layers], "expert": [...]} (layers
    with `.mlp.down_proj`) and implements `_attach(name)`: the torch hooks that make one point call
    `self._run(name, act)`. They are attached while the point has a hook and removed with its last one:
    a torch hook costs Python on every layer call (27 ms of a 0.41 s chunk for all 240 of SmolVLA-135's,
    benchmarks/bench_models.py), so an unhooked pass runs none."""

    def _init_hooks(self, layers: dict[str, list]) -> None:
        self._layers = layers
        self._hooks: dict[str, list[HookFn]] = defaultdict(list)
        self._handles: dict[str, list] = {}  # the torch hooks of each point that has a hook
        self._fired: dict[str, int] = defaultdict(int)
        self._pad_mask: torch.Tensor | None = None  # [B, T] valid tokens of the current VLM pass
        self._layout: dict[str, slice] = {}  # token positions of each input in the last prefix pass
        self._stop_event = None  # see interruptible()
        self.control_step: int | None = None

    # ----- names and checks --------------------------------------------------------------------
    def hook_names(self) -> list[str]:
        return [hook_name(m, l, k) for m, layers in self._layers.items() for l in range(len(layers)) for k in KINDS]

    def check_layer(self, module: str, layer: int) -> None:
        if module not in self._layers:
            raise ValueError(f"module {module!r}: this model's layers are {' and '.join(map(repr, self._layers))}")
        n = len(self._layers[module])
        if isinstance(layer, bool) or not isinstance(layer, (int, np.integer)) or not 0 <= layer < n:
            raise IndexError(f"{module} layer {layer} out of range: valid layers are 0..{n - 1}")

    def check_neuron(self, module: str, layer: int, index: int) -> None:
        self.check_layer(module, layer)
        n = self._layers[module][layer].mlp.down_proj.in_features
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < n:
            raise IndexError(f"neuron {index} of {module} layer {layer} out of range: valid indices are 0..{n - 1}")

    def check_hook(self, name: str, editing: bool = True) -> tuple[str, int, str]:
        module, layer, kind = parse_hook_name(name)
        self.check_layer(module, layer)
        return module, layer, kind

    # ----- adding hooks ------------------------------------------------------------------------
    @contextmanager
    def hooks(self, fwd_hooks: Iterable[tuple[str, HookFn]], editing: bool = True):
        """Add hooks for the duration of the block; they are removed on exit and on exception."""
        added = []
        try:
            for name, fn in fwd_hooks:
                self.check_hook(name, editing)
                if name not in self._handles:
                    self._handles[name] = self._attach(name)
                self._hooks[name].append(fn)
                added.append((name, fn))
            yield self
        finally:
            for name, fn in added:
                self._hooks[name].remove(fn)
                if not self._hooks[name]:
                    del self._hooks[name]
            for name in [n for n in self._handles if n not in self._hooks]:  # also one whose fn never got added
                for handle in self._handles.pop(name):
                    handle.remove()

    def _attach(self, name: str) -> list:
        """Register the torch hooks of point `name` (already checked); return their handles."""
        raise NotImplementedError(f"{type(self).__name__} must say how hook point {name} is read")

    @contextmanager
    def run_with_cache(self, names: Iterable[str]):
        """Record detached copies of activations: cache[name] is a list, one tensor per fire."""
        cache: dict[str, list[torch.Tensor]] = {n: [] for n in names}

        def save(act, ctx):
            cache[ctx.name].append(act.detach().clone())

        with self.hooks([(n, save) for n in cache], editing=False):
            yield cache

    def prefix_layout(self) -> dict[str, slice]:
        """Where each input sits in the last VLM prefix pass: {"image", "text", "state"} -> token positions
        (an empty slice for an input the model does not read), so a steer can name them; {} before any pass."""
        return dict(self._layout)

    # ----- counting and stopping ---------------------------------------------------------------
    def fired(self) -> dict[str, int]:
        """How often each hook point with a hook attached fired since the last reset_counts()."""
        return dict(self._fired)

    def reset_counts(self) -> None:
        self._fired.clear()

    @contextmanager
    def counts_kept(self):
        """Fire counts and control_step are as they were once the block ends: an analysis pass inside a
        rollout (the live saliency map) is not counted as the rollout's."""
        fired, step = dict(self._fired), self.control_step
        try:
            yield
        finally:
            self._fired.clear()
            self._fired.update(fired)
            self.control_step = step

    @contextmanager
    def interruptible(self, stop_event):
        """Inside the block, setting `stop_event` aborts a running forward pass at the next layer with
        RolloutStopped: a new chunk can take seconds on a loaded CPU, and a stop must not wait for it."""
        previous, self._stop_event = self._stop_event, stop_event
        handles = []
        try:
            for module, layers in (self._layers.items() if stop_event is not None else ()):  # None: nothing to check
                for l, layer in enumerate(layers):
                    def check(mod, args, name=hook_name(module, l, "mlp.act")):
                        if self._stop_event is not None and self._stop_event.is_set():
                            raise RolloutStopped(name)
                    handles.append(layer.mlp.down_proj.register_forward_pre_hook(check))
            yield
        finally:
            for handle in handles:
                handle.remove()
            self._stop_event = previous

    def _run(self, name: str, act: torch.Tensor) -> torch.Tensor | None:
        fns = self._hooks.get(name)
        if not fns:
            return None
        self._fired[name] += 1
        module, layer, kind = parse_hook_name(name)
        ctx = HookContext(name, module, layer, kind, self.control_step, self._pad_mask if module == "vlm" else None)
        return run_hooks(fns, act, ctx)


@dataclass
class ModelInfo:
    name: str
    n_vlm_layers: int
    n_expert_layers: int
    d_model: int
    d_mlp: int
    d_expert: int
    d_expert_mlp: int
    vocab_size: int
    chunk_size: int
    n_action_steps: int
    cameras: tuple[str, ...]
    state_dim: int
    action_dim: int
    image_size: int = 256  # the square camera resolution the policy was trained on (its image features)
    # SmolVLA's expert reads each VLM layer's input, so the last VLM layer cannot reach the actions; in a
    # decoder that emits action tokens (LlamaVLA) every layer does.
    last_vlm_layer_inert: bool = True
    # The start noise of one chunk without the batch dim (SmolVLA: (chunk, max_action_dim) for flow
    # matching); None for a model that does not denoise (LlamaVLA decodes greedily).
    noise_shape: tuple[int, ...] | None = None
    weights_file: str = ""  # the file the weights were loaded from ("" when built in memory): provenance

    @property
    def steerable_vlm_layers(self) -> range:
        return range(self.n_vlm_layers - 1 if self.last_vlm_layer_inert else self.n_vlm_layers)


@runtime_checkable
class VLAModel(Protocol):
    """What a policy adapter offers: rollouts, sweeps, steering, SAEs, attribution, what-if, vocabulary
    analysis, the app and the CLI use nothing else. tests/models/test_contract.py runs the same checks on
    every implementation (HookedVLA, LlamaVLA).

    Observations are LeRobot-format dicts as core.sim.libero returns them (`observation.images.<cam>`
    [B, 3, H, W] in [0, 1], `observation.state`, `task` a string or list of strings); actions are numpy
    float64 [action_dim] in the simulator's units (LIBERO: OSC deltas, gripper -1 open / +1 close)."""

    info: ModelInfo
    device: str
    state_keys: list[str]  # observation entries concatenated into the policy's state ([] if it reads none)
    control_step: int | None  # the step passed to the last select_action/predict_chunk/run_prefix

    # hook points: names, checks (IndexError/ValueError naming the valid range), temporary hooks
    def hook_names(self) -> list[str]: ...
    def check_layer(self, module: str, layer: int) -> None: ...
    def check_neuron(self, module: str, layer: int, index: int) -> None: ...
    def check_hook(self, name: str, editing: bool = True) -> tuple[str, int, str]: ...
    def hooks(self, fwd_hooks: Iterable[tuple[str, HookFn]], editing: bool = True) -> ContextManager: ...
    def run_with_cache(self, names: Iterable[str]) -> ContextManager[dict[str, list[torch.Tensor]]]: ...
    def fired(self) -> dict[str, int]: ...
    def reset_counts(self) -> None: ...
    def counts_kept(self): ...  # context manager: fire counts and control_step restored after the block
    def prefix_layout(self) -> dict[str, slice]: ...
    def text_tokens(self) -> list[str]: ...  # the tokens at prefix_layout()["text"], as strings
    def interruptible(self, stop_event) -> ContextManager: ...

    # acting
    def reset(self) -> None: ...
    def prepare(self, obs: dict) -> dict: ...
    def select_action(self, obs: dict, step: int | None = None, noise: torch.Tensor | None = None) -> np.ndarray: ...
    def needs_new_chunk(self) -> bool: ...
    def predict_chunk(self, obs: dict, step: int | None = None,
                      noise: torch.Tensor | None = None) -> np.ndarray: ...
    def run_prefix(self, obs: dict, step: int | None = None) -> None: ...
    # [chunk, action_dim] in real action units, differentiable w.r.t. every hooked activation (attribution);
    # `noise` as from chunk_noise(model, seed), the same values predict_chunk gives under no_grad
    def action_chunk(self, obs: dict, noise: torch.Tensor | None = None) -> torch.Tensor: ...
    # [T_prefix] the attention of the action's queries on each prefix token (mean over heads and layers)
    def action_attention(self, obs: dict, noise: torch.Tensor | None = None) -> torch.Tensor: ...
    def example_observation(self, task: str = ..., seed: int = 0) -> dict: ...

    # weights
    def language_weights(self) -> LanguageWeights: ...


def chunk_noise(model, seed: int) -> torch.Tensor | None:
    """The start noise of one chunk, [1, *info.noise_shape], from its own seeded generator (the global RNG
    is untouched); None for a model that does not denoise."""
    shape = model.info.noise_shape
    if shape is None:
        return None
    g = torch.Generator().manual_seed(int(seed))
    return torch.randn((1, *shape), generator=g).to(model.device)


def run_hooks(fns: list[HookFn], act: torch.Tensor, ctx: HookContext) -> torch.Tensor | None:
    """Apply hook functions in order; None when none of them replaced the activation."""
    out = act
    for fn in list(fns):
        new = fn(out, ctx)
        if new is not None:
            if new.shape != out.shape:
                raise ValueError(f"hook on {ctx.name} returned shape {tuple(new.shape)}, expected {tuple(out.shape)}")
            out = new
    return None if out is act else out


def last_token_index(pad_mask: torch.Tensor) -> torch.Tensor:
    """[B] position of the last valid (True) token of each row of a [B, T] pad mask."""
    return pad_mask.long().cumsum(1).argmax(1)

