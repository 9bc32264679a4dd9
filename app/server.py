"""The VLA Lens dashboard: a viser app, thin over core (model, sim, steering, rollouts, analysis).

Threads: viser's event loop + its callback pool (UI), and one `RolloutWorker` that owns the env and runs
every rollout, compare and sweep. UI callbacks only submit jobs; worker callbacks push poses, metrics
and images back through viser handles (thread-safe message queues).

Tabs: all GUI and scene state lives in `server.gui`/`server.scene`, so every tab sees the same session
(one robot, one rollout); a new tab gets the current state replayed. Bind 127.0.0.1 unless --host.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

from app.controls import Controls
from app.export import export_rollout, sweep_report_html
from app.panels.camera import CameraPanel
from app.panels.coactivation import CoactivationPanel
from app.panels.density import DensityPanel
from app.panels.metrics import MetricsPanel
from app.panels.vocab import VocabPanel
from app.scene_view import Replay, SceneView, poses_by_step
from app.worker import RolloutWorker

SWEEP_MULTIPLIERS = (0.0, 0.5, 1.0, 2.0)


class Dashboard:
    def __init__(self, model, suite="libero_object", task=0, init=0, seed=0, steps=100, host="127.0.0.1",
                 port=8080, face_budget=50_000, sim_factory=None, export_dir="runs/dashboard", load=True):
        import viser

        self.model, self.export_dir = model, Path(export_dir)
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server.gui.configure_theme(control_width="large", dark_mode=False)
        self.view = SceneView(self.server, face_budget=face_budget)
        gui = self.server.gui
        tabs = gui.add_tab_group()
        with tabs.add_tab("Steer"):
            self.controls = Controls(gui, model.info.n_vlm_layers, suite, task, init, seed, steps)
        with tabs.add_tab("Observe"):
            self.camera = CameraPanel(gui)
            self.metrics = MetricsPanel(gui)
            self.coact = CoactivationPanel(gui, on_pick=self._pick_sae)
        with tabs.add_tab("Analyse"):
            self.vocab = VocabPanel(gui, model, on_pick=self.controls.add)
            self.density = DensityPanel(gui, model)
        self.worker = RolloutWorker(model, sim_factory)
        self.worker.on_sim.append(self._on_sim)
        self.last = None  # (Rollout, extras) of the latest finished rollout
        self._ghost_steps: dict = {}
        self._replay: Replay | None = None
        self._counter = 0
        self._stop_t, self.stop_latency_s = None, None
        self.done_event = threading.Event()  # set whenever a rollout job finishes (tests, benchmark)
        c = self.controls
        c.run.on_click(lambda _: self.run())
        c.stop.on_click(lambda _: self.stop())
        c.reset.on_click(lambda _: self.reset())
        c.compare.on_click(lambda _: self.compare())
        c.sweep.on_click(lambda _: self.sweep())
        c.export.on_click(lambda _: self.export())
        c.replay.on_update(lambda _: self._replay.show(c.replay.value) if self._replay and not self.worker.busy.is_set() else None)
        if load:
            self.reset()

    # -- jobs -------------------------------------------------------------------------------------
    def reset(self) -> None:
        self._status("loading the task (first load ≈ 20 s)…")
        self.controls.set_busy(True)
        self.worker.load(done=self._loaded, **self.controls.sim_params())

    def _loaded(self, sim, error) -> None:
        self.controls.set_busy(False)
        if error:
            self._status(f"**load failed:** {error}")
            return
        sim.reset()
        self.view.push_data(sim.mj_data)
        self.camera.show(instruction=sim.instruction)
        self._status(f"ready · {sim.suite} task {sim.task} init {sim.init}: *{sim.instruction}*")

    def _on_sim(self, sim) -> None:
        self.view.load_model(sim.mj_model, sim.mj_data)
        pos, look = self.view.focus(sim.mj_data)
        self.server.initial_camera.position, self.server.initial_camera.look_at = pos, look
        for client in self.server.get_clients().values():  # tabs already open: move them too
            client.camera.position, client.camera.look_at = pos, look

    def run(self, spec_fn=None, label: str = "rollout", then=None, ghost_from=None) -> None:
        """Submit one live rollout. `spec_fn` defaults to the controls (live α); `then(result)` after."""
        c = self.controls
        if self.worker.sim_params != c.sim_params():
            self.worker.load(done=lambda s, e: self._loaded(s, e) if e else None, **c.sim_params())
        self._counter += 1
        rid = f"dash-{int(time.time())}-{self._counter}"
        c.set_busy(True)
        self.done_event.clear()
        self.metrics.reset()
        self._ghost_steps = poses_by_step(ghost_from.poses) if ghost_from is not None else {}
        self._status(f"running {label}…")
        steps = int(c.steps.value)

        def done(result, error):
            c.set_busy(False)
            if self._stop_t is not None:  # server-side stop latency: click received → rollout ended
                self.stop_latency_s, self._stop_t = time.perf_counter() - self._stop_t, None
            if error:
                self._status(f"**{label} failed:** {error}")
            else:
                ro, extras = result
                extras["seed"] = int(c.seed.value)
                self.last = result
                self.metrics.flush()
                self._replay = Replay(self.view, ro.poses)
                c.replay.max = max(1, self._replay.max_step)
                c.replay.value = self._replay.max_step
                why = "stopped" if ro.stopped else ("success" if ro.metrics["success"] else "done")
                self._status(f"{label} {why}: {ro.metrics['steps']} steps in {extras['wall_s']:.1f} s · spec `{ro.spec}`")
            self.done_event.set()
            if then is not None and not error and not result[0].stopped:
                then(result)

        self.worker.rollout(done=done, spec_fn=spec_fn or c.current_spec, steps=steps, seed=int(c.seed.value),
                            instruction=c.instruction.value.strip() or None, on_step=self._on_step, rollout_id=rid)

    def _on_step(self, rec, poses, frame, live) -> None:
        self.view.push(poses)
        if self._ghost_steps:
            g = self._ghost_steps.get(rec["step"]) or self._ghost_steps.get(max(self._ghost_steps))
            self.view.push(g, ghost=True)
        self.metrics.add(rec)
        self.controls.progress.value = 100.0 * (rec["step"] + 1) / max(1, int(self.controls.steps.value))
        if frame is not None:
            self.camera.show(frame)
            self.coact.update(live.latents(), self.controls.state.intended_features())

    def stop(self) -> None:
        self._stop_t = time.perf_counter()
        self.worker.stop()
        self._status("stopping…")

    def compare(self) -> None:
        """Baseline (no steering) then steered, same seed and init; the steered run shows the baseline
        as a translucent ghost, and the metric deltas appear under the live metrics."""
        ghost = bool(self.controls.ghost.value)

        def steered(base_result):
            base = base_result[0]
            if ghost:
                self.view.add_ghost()
            self.run(label="steered", ghost_from=base if ghost else None,
                     then=lambda res: self.metrics.show_delta(base.metrics, res[0].metrics))

        self.view.remove_ghost()
        self.run(spec_fn=self.controls.baseline_spec, label="baseline", then=steered)

    def sweep(self) -> None:
        """A small α sweep (global multiplier × the current features), one rollout each, then a report."""
        import copy

        with self.controls.lock:
            base_state = copy.deepcopy(self.controls.state)
        rows, todo = [], list(SWEEP_MULTIPLIERS)

        def next_one(result=None):
            if result is not None:
                rows.append(dict(multiplier=todo.pop(0), spec=result[0].spec, metrics=result[0].metrics))
                self.controls.report.content = sweep_report_html(rows)
            if not todo:
                self._status(f"sweep done: {len(rows)} rollouts")
                return
            st = copy.deepcopy(base_state)
            st.multiplier = base_state.multiplier * todo[0]
            spec = st.spec()
            self.run(spec_fn=lambda: spec, label=f"sweep {len(rows) + 1}/{len(SWEEP_MULTIPLIERS)}", then=next_one)

        self.controls.report.content = "<i>sweeping…</i>"
        next_one()

    def export(self) -> None:
        if self.last is None:
            self._status("nothing to export yet: run a rollout first")
            return
        ro, extras = self.last
        out = export_rollout(ro, extras, self.export_dir, self.model.info.name)
        self._status(f"exported to `{out}`")

    def _pick_sae(self, feature: str) -> None:
        if not self.controls.state.mode.startswith("SAE"):
            self.controls.mode.value = "SAE feature"
            self.controls.sync()
        self.controls.add(feature)

    def _status(self, text: str) -> None:
        self.controls.status.content = text

    def close(self) -> None:
        self.worker.shutdown()
        self.server.stop()


def serve(model, **kwargs) -> None:
    app = Dashboard(model, **kwargs)
    print(f"[vlalens] dashboard on http://{kwargs.get('host', '127.0.0.1')}:{app.server.get_port()}", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        app.close()
