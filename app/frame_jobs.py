"""The dashboard's side jobs at the current observation, run in the worker between control steps (so a
running rollout never waits for them): the what-if preview (core.experiments.whatif: steered vs
unsteered chunk, same noise, drawn as two paths) and the Effect tab's analyses (neuron effects, token
types, direction scans: what `vlalens attribute|tokens|scan` compute, on this frame).

A mixin of `app.server.Dashboard`: it uses the dashboard's controls, worker, what-if view and model."""

from __future__ import annotations

import time

from app.panels.effect import SCAN_ALPHA, SCAN_LAYERS, SCAN_RANDOM


class FrameJobs:
    def preview(self, spec: str | None = None) -> None:
        """Steered vs unsteered chunk at the current observation (same noise), drawn as two paths."""
        if not self.whatif_enabled or self.worker is None:
            return
        spec = self.controls.current_spec() if spec is None else spec
        self._previewed = spec
        t_asked = time.perf_counter()
        seed = int(self.controls.seed.value)
        instruction = self.controls.instruction.value.strip() or None

        draws = self._control_draws(spec)

        def fn(w):
            from core.experiments.whatif import preview
            from core.steering.kinds.target import as_running
            from core.steering.spec import format_spec, parse_spec

            if w.sim is None:
                return None
            live = w._live.controllers if w._live is not None else []
            run = format_spec(as_running(parse_spec(spec), live)) if "target:" in spec else spec  # α it has reached
            obs = w.observation()
            if instruction:
                obs["task"] = [instruction]
            step = getattr(self, "_step", 0) if w._live is not None else w.sim.steps  # the step this observation is at
            # The unsteered chunk depends on the observation and noise only: reuse it while they stay.
            key = (id(w.sim), w.sim.steps, self._counter, seed, obs["task"][0])
            base = self._base_chunk[1] if self._base_chunk[0] == key else None
            res = preview(self.model, obs, w.sim.eef_pos, run, noise_seed=seed, step=step, base=base,
                          control_draws=draws)
            self._base_chunk = (key, res.base)
            return res, step

        def done(result, error):
            if error:
                self.whatif.summary.content = f"<div id='vlalens-whatif'><b>what-if failed:</b> {error}</div>"
            elif result is not None:
                self.whatif.draw(*result, latency_s=time.perf_counter() - t_asked)

        self.worker.side("whatif", fn, done)

    def _control_draws(self, spec: str) -> int:
        """The "random controls" N for `spec` (what-if paths, compare rollouts); 0 when the spec has no
        matched control (a prompt alone, expert neurons, mode=set): then it runs without them."""
        from core.steering.spec import SpecError, matched_control

        n = int(self.whatif.random_controls.value)
        try:
            return n if n and matched_control(spec) else 0
        except SpecError:
            return 0

    def _at_frame(self, key: str, analyse, done) -> None:
        """`analyse(obs, seed)` on the current observation (under the typed instruction, if any) in the worker,
        then `done(result, error)`: the Effect tab's analyses."""
        seed = int(self.controls.seed.value)
        instruction = self.controls.instruction.value.strip() or None

        def fn(w):
            obs = w.observation()
            if instruction:
                obs["task"] = [instruction]
            return analyse(obs, seed)

        self.worker.side(key, fn, done)

    def _effect(self, metric: str, contrast, done) -> None:
        def analyse(obs, seed):
            from core.analysis.attribution import attribute
            from core.analysis.contrasts import contrast_prompts

            df = attribute(self.model, metric, [obs], contrast=contrast, noise_seed=seed)
            df.attrs["prompts"] = list(contrast_prompts(obs["task"][0], df.attrs["contrast"]))  # the words it ran on
            return df

        self._at_frame("effect", analyse, done)

    def _tokens(self, metric: str, done) -> None:
        from core.analysis.token_attribution import attribute_tokens

        self._at_frame("tokens", lambda obs, seed: attribute_tokens(self.model, metric, [obs], noise_seed=seed), done)

    def _scan(self, direction: str | None, metric: str, done) -> None:
        def analyse(obs, seed):
            from core.analysis.direction_scan import scan
            from core.analysis.directions import cached_direction, object_direction

            if direction is None:  # an object's direction, built at this frame (the Effect tab's toward: metric)
                steerable = [l for l in self.model.info.steerable_vlm_layers if l <= SCAN_LAYERS]
                d = object_direction(self.model, [obs], metric.split(":", 1)[1], steerable, seed, "dashboard frame")
            else:
                d = cached_direction(direction)
            layers = [l for l in d.layers if l <= SCAN_LAYERS]  # where the prompt's effect runs (docs/results)
            return scan(self.model, d, [obs], alphas=(-SCAN_ALPHA, SCAN_ALPHA), n_random=SCAN_RANDOM,
                        layers=layers, positions="text", noise_seed=seed)

        self._at_frame("scan", analyse, done)
