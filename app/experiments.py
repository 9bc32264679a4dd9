"""The dashboard's experiment jobs: compare (baseline then steered, the baseline as a ghost), the
α-multiplier sweep, and export. Each is the core function `vlalens compare|sweep|export` runs, fed the
dashboard's controls and run live in the worker through `_live_runner`; results go to the dashboard's
ResultStore (`vlalens report` reads it).

A mixin of `app.server.Dashboard`: it uses the dashboard's controls, views, worker and `last`."""

from __future__ import annotations

from app.scene_view import Replay, poses_by_step


class Experiments:
    def compare(self) -> None:
        """Baseline then steered from one seed and init: core.experiments.compare (what `vlalens compare`
        runs) in the worker, each rollout live in the 3D view; the steered one shows the baseline as a
        translucent ghost, the deltas appear under the live metrics, and the rollouts go into the
        dashboard's results dir (export writes the pair as one side-by-side video). "random controls" N
        adds N rollouts of the spec's matched random control, ranked against in the delta table."""
        from core.experiments.compare import compare

        spec = self.controls.current_spec()
        if spec == "none":
            self._status("compare needs a steer: add a feature or type a spec first")
            return
        ghost = bool(self.controls.ghost.value)
        self.view.remove_ghost()
        draws = self._control_draws(spec)

        def fn(w):
            c = self.controls
            cmp = compare(self.model, w.sim, spec, seed=int(c.seed.value), steps=int(c.steps.value),
                          instruction=self._instruction(), out=self.results_dir, run=self._live_runner(w, ghost),
                          control_draws=draws)
            self.last_compare = cmp
            return cmp

        def done(cmp, error):
            self._ghost_steps = {}
            if cmp is not None:
                self.metrics.show_delta(cmp.base_metrics, cmp.steered_metrics, cmp.control_metrics,
                                        cmp.above_controls())
            self._experiment_done("compare", error, 2 + draws)

        self._experiment_start("compare")
        self.worker.call(fn, done)

    def sweep(self) -> None:
        """The α-multiplier sweep of the current spec (core.experiments.compare.multiplier_sweep, through
        the ResultStore like `vlalens sweep`: `vlalens report` reads the dashboard's results dir)."""
        from app.export import sweep_report_html
        from core.experiments.compare import MULTIPLIERS, multiplier_sweep

        spec = self.controls.current_spec()

        def fn(w):
            res = multiplier_sweep(self.model, w.sim, spec, MULTIPLIERS, seed=int(self.controls.seed.value),
                                   steps=int(self.controls.steps.value), instruction=self._instruction(),
                                   out=self.results_dir, run=self._live_runner(w, False))
            self.controls.report.content = sweep_report_html(res.table())
            return res

        self.controls.report.content = "<i>sweeping…</i>"
        self._experiment_start("sweep")
        self.worker.call(fn, lambda res, error: self._experiment_done("sweep", error, len(res.rows) if res else 0))

    def _instruction(self) -> str | None:
        return self.controls.instruction.value.strip() or None

    def _live_runner(self, w, ghost: bool):
        """core's `run(spec, rollout_id)` for an experiment in the worker thread: each rollout live in
        the 3D view and metrics (the first one becomes the ghost of the next when `ghost`)."""
        def run(spec: str, rid: str):
            self.metrics.reset()
            self._step = 0
            self._status(f"running `{spec}`…")
            # Studies: a rollout stops at success, whatever the "stop at success" box says.
            ro, extras = w.run(spec_fn=lambda: spec, steps=int(self.controls.steps.value),
                               seed=int(self.controls.seed.value), instruction=self._instruction(),
                               on_step=self._on_step, rollout_id=rid)
            extras["seed"] = int(self.controls.seed.value)
            self.last = (ro, extras)
            self._frames[rid] = extras.get("frames") or []
            self.metrics.flush()
            if ghost and not self._ghost_steps:
                self.view.add_ghost()
                self._ghost_steps = poses_by_step(ro.poses)
            return ro
        return run

    def _experiment_start(self, label: str) -> None:
        self.controls.set_busy(True)
        self.done_event.clear()
        self._ghost_steps, self._frames, self.last_compare = {}, {}, None
        self._status(f"running {label}…")

    def _experiment_done(self, label: str, error, n_rollouts: int) -> None:
        self.controls.set_busy(False)
        if error:
            self._status(f"**{label} {'stopped' if 'RolloutStopped' in error else 'failed'}:** {error}")
        else:
            self._status(f"{label} done: {n_rollouts} rollouts in `{self.results_dir}`")
            if self.last is not None:
                self._replay = Replay(self.view, self.last[0].poses)
                self.controls.replay.max = max(1, self._replay.max_step)
                self.controls.replay.value = self._replay.max_step
        self.done_event.set()

    def export(self) -> None:
        """The latest rollout (frames as recorded live, one per chunk) and, after a compare, the pair
        as one side-by-side video: core.experiments.export, what `vlalens export` writes."""
        from core.experiments.export import export_pair, export_rollout
        from core.sim.libero import CONTROL_HZ

        if self.last is None:
            self._status("nothing to export yet: run a rollout first")
            return
        ro, extras = self.last
        out = export_rollout(self.export_dir, ro.rollout_id, ro.steps, ro.poses, self._manifest(ro, extras),
                             extras.get("frames"), fps=CONTROL_HZ / self.model.info.n_action_steps)
        cmp = self.last_compare
        if cmp is not None and cmp.steered is ro:
            base_frames = self._frames.get(cmp.base.rollout_id)
            if base_frames:
                export_pair(self.export_dir, base_frames, extras.get("frames") or [],
                            dict(baseline=cmp.ids[0], steered=cmp.ids[1], spec=cmp.spec, init=cmp.episode.init,
                                 seed=cmp.episode.seed), fps=CONTROL_HZ / self.model.info.n_action_steps)
        self._status(f"exported to `{out}`")

    def _manifest(self, ro, extras) -> dict:
        """core's manifest schema (core.experiments.export.rollout_manifest), plus the live spec history."""
        from core.experiments.export import provenance_of, rollout_manifest
        from core.experiments.store import results_row

        sim, history = extras.get("sim", {}), extras.get("spec_history", [])
        row = results_row(ro.rollout_id, self.model.info.name, sim.get("suite"), sim.get("task"), sim.get("init"),
                          extras.get("seed"), ro.spec, rollout=ro)
        if not getattr(ro, "provenance", None):
            row.update(provenance_of(self.model, ro.spec))
        return rollout_manifest(row, "policy camera images at each action-chunk start (the frames the policy saw)",
                                base_instruction=extras.get("base_instruction"), stopped=ro.stopped,
                                spec_history=[{"from_step": s, "spec": sp} for s, sp in history],
                                spec_changed_mid_rollout=len(history) > 1)
