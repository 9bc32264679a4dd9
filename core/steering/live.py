"""The steers of a running rollout: the hooks of the current spec, re-read and swapped at chunk starts.

One object for every rollout, so the CLI and the dashboard run one loop (core.experiments.rollout):
a fixed spec is a LiveSteers whose spec never changes; the dashboard's reads the UI at every chunk start.
At each chunk start the rollout calls `at_chunk(step, eef, actions)`: the spec is re-read (a changed one is
parsed, resolved and validated, then its hooks replace the old ones; a `target:` controller of the same
inner steer carries its α over), then the controllers set their α from the steps so far. Then, with the
chunk's observation, `start_noise(obs, step)`: the chunk's start noise, drawn here when a controller
needs the chunk's unsteered twin (computed here, from the same noise). Every change is kept as
(step, spec) in `history`.
"""

from __future__ import annotations

import threading
from contextlib import ExitStack, contextmanager
from typing import Callable


class LiveSteers:
    def __init__(self, model, steers=(), spec_fn: Callable[[], str] | None = None, record: bool = False):
        """`steers`: a fixed spec (string or parsed steers); `spec_fn`: read at every chunk start instead.
        `record`: SAE edits keep their latents (the dashboard's co-activation bars)."""
        from core.steering.spec import as_steers, format_spec

        if spec_fn is not None and as_steers(steers):
            raise ValueError("give a fixed spec (steers) or a spec_fn read at every chunk start, not both")
        self.model, self.record = model, record
        # Held by whatever runs the model while a rollout goes on: the background chunk of an async rollout,
        # a side job (suspended) or an analysis pass (quiet); one model pass at a time, hooks never changed
        # under a running one.
        self.busy = threading.RLock()
        self._fixed = as_steers(steers) if spec_fn is None else None
        self.spec_fn = spec_fn or (lambda: format_spec(self._fixed))
        self.spec: str | None = None  # the spec whose hooks are on
        self.steers: list = []  # its steers, resolved: what runs
        self.controllers: list = []  # its feedback steers (target:), fed at every chunk start
        self.sae_edits: list = []  # its SAE edits that record latents
        self.history: list[tuple[int, str]] = []
        self.resolved: list[str] = []  # history's specs with random draws and concepts replaced by neurons
        self.used: dict[str, object] = {}  # every resolved steer that ran, by its spec (provenance)
        self._hooks: list = []
        self._prepared: tuple | None = None  # (spec, steers, hooks) built by prepare(), used at the first chunk
        self._stack, self._on = ExitStack(), False

    # ----- what the rollout calls ----------------------------------------------------------------
    def prepare(self) -> None:
        """Parse, resolve and validate the first spec before anything runs: a bad layer, neuron or SAE
        fails here, before a simulator is built. The hooks go on at the first chunk."""
        spec = self.spec_fn()
        self._prepared = (spec, *self._build(spec))

    def at_chunk(self, step: int, eef: list, actions: list) -> None:
        """Before the chunk that starts at `step` (eef[j] = the position before step j, actions[j] the action
        of step j): the current spec's hooks on, then its controllers' α set from the steps since their last chunk."""
        spec = self.spec_fn()
        if spec != self.spec:
            self._swap(spec, step)
        for c in self.controllers:
            c.on_chunk(step, eef, actions)

    def start_noise(self, obs: dict, step: int):
        """The start noise for the chunk at `step` when a controller compares it with its unsteered twin (the
        twins computed here, from it: pass it to the model's pass), else None (the model draws its own).
        Drawn from torch's default generator as LeRobot's sample_noise does."""
        import torch

        twins = [c for c in self.controllers if c.twin]
        if not twins:
            return None
        shape = self.model.info.noise_shape
        noise = None if shape is None else torch.normal(0.0, 1.0, (1, *shape), dtype=torch.float32).to(self.model.device)
        for c in twins:
            with self.quiet(step):  # the twin's hook fires count nothing
                c.twin_chunk(self.model, obs, step, noise)
        return noise

    def close(self) -> None:
        """All hooks off (also after an error: the rollout calls it in a finally)."""
        self._stack.close()
        self._stack, self._on = ExitStack(), False

    # ----- reading ---------------------------------------------------------------------------------
    @property
    def alpha(self) -> float:
        """The first controller's α now (NaN without one): the step table's `alpha` column."""
        return self.controllers[0].alpha_now if self.controllers else float("nan")

    def latents(self):
        """(z_steered, z_base) [N, d_sae] at the last token of every recorded fire, or None."""
        import torch

        recs = [r for e in self.sae_edits for r in e.records]
        if not recs:
            return None
        return torch.cat([r["z_edit"] for r in recs]), torch.cat([r["z"] for r in recs])

    @contextmanager
    def suspended(self):
        """The hooks off inside (a side job sees the bare model), the same ones back on after."""
        with self.busy:
            on = self._on
            self.close()
            try:
                yield
            finally:
                if on:
                    self._attach()

    @contextmanager
    def quiet(self, step: int | None):
        """The hooks act inside but record nothing, at control step `step` (a `steps=` window holds), and
        the model's fire counts and control step are as before after: an analysis pass on the steered
        model (the live saliency map) leaves the rollout's co-activation and `hooks_fired` alone."""
        model, saved = self.model, [(e, e.record) for e in self.sae_edits]
        for e, _ in saved:
            e.record = False
        try:
            with self.busy, model.counts_kept():
                model.control_step = step
                yield
        finally:
            for e, was in saved:
                e.record = was

    # ----- inside --------------------------------------------------------------------------------
    def _build(self, spec: str) -> tuple[list, list]:
        from core.steering.apply import steer_hooks
        from core.steering.spec import parse_spec

        steers = [s.resolve(self.model) for s in (self._fixed if self._fixed is not None else parse_spec(spec))]
        for s in steers:
            s.validate(self.model)
        return steers, steer_hooks(self.model, steers, record=self.record)  # all first: a bad spec raises here

    def _swap(self, spec: str, step: int) -> None:
        from core.steering.spec import format_spec

        if self._prepared is not None and self._prepared[0] == spec:
            steers, hooks = self._prepared[1:]
        else:
            steers, hooks = self._build(spec)
        self._prepared = None
        controllers = [s for s in steers if hasattr(s, "on_chunk")]
        for new, old in zip(controllers, self.controllers):
            new.carry_from(old)  # a new target for the same inner steer continues its controller
        self.close()
        self.spec, self.steers, self._hooks, self.controllers = spec, steers, hooks, controllers
        self.sae_edits = [fn for _, fn in hooks if getattr(fn, "record", False)]
        for s in steers:
            self.used.setdefault(format_spec([s]), s)
        self.history.append((step, spec))
        self.resolved.append(format_spec(steers))
        self._attach()

    def _attach(self) -> None:
        self._stack.enter_context(self.model.hooks(self._hooks))
        self._on = True
