"""The VLA Lens dashboard: a viser app, thin over core (model, sim, steering, rollouts, analysis).

Threads: viser's event loop + its callback pool (UI), and one `RolloutWorker` that owns the env and runs
every rollout, compare and sweep. UI callbacks only submit jobs; worker callbacks push poses, metrics
and images back through viser handles (thread-safe message queues).

Layout (viser 1.1 panels): the control panel docked left (run, steering: spec, mode, one α slider per
feature), a "Live" panel docked right (what-if summary, live metrics, co-activation bars, policy camera)
and an "Analyse" panel below it (vocabulary, effect list, density tabs). So while a rollout runs the
α sliders, the metrics and the co-activation bars are all in view beside the 3D scene, and analysis is
one tab click away without covering the controls.

Experiments (compare, α sweep, export) are the `Experiments` mixin in app/experiments.py; the what-if
preview and the Effect tab's analyses at the current frame, the `FrameJobs` mixin in app/frame_jobs.py.

What-if: every spec change (an α moved, a feature added, a spec typed) asks the worker for a preview
(core.experiments.whatif) at the current observation; the two predicted paths are drawn in 3D.

Browser tabs: all GUI and scene state lives in `server.gui`/`server.scene`, so every tab sees the same
session (one robot, one rollout); a new tab gets the current state replayed. Bind 127.0.0.1: viser has no
authentication, so a host beyond loopback needs allow_remote, and then spec paths are confined to the
asset and cache dirs (core.paths.confine_paths; docs/sharing.md).
"""

from __future__ import annotations

import html
import threading
import time
from pathlib import Path

from app.bridge import DomIds
from app.controls import Controls
from app.experiments import Experiments
from app.frame_jobs import FrameJobs
from app.panels.camera import CameraPanel
from app.panels.coactivation import CoactivationPanel
from app.panels.density import DensityPanel
from app.panels.knows import KnowsPanel
from app.panels.direction import DirectionPanel
from app.panels.effect import EffectPanel
from app.panels.metrics import MetricsPanel
from app.panels.vocab import VocabPanel
from app.panels.whatif import WhatIfView
from app.scene_view import Replay, SceneView, poses_by_step
from app.worker import RolloutWorker
from core.analysis.failure import check_meter_policy
from core.sim.objects import object_word

NOTHING_TO_STOP = " · *stop: nothing is running*"
SCENE_PERIOD_S = 0.1  # at most 10 scene updates/s during a rollout: what a software-WebGL browser draws


class Dashboard(Experiments, FrameJobs):
    def __init__(self, model, suite="libero_object", task=0, init=0, seed=0, steps=100, host="127.0.0.1",
                 port=8080, face_budget=50_000, sim_factory=None, export_dir="runs/dashboard", load=True,
                 scene_period_s=SCENE_PERIOD_S, whatif=True, allow_remote=False):
        import viser

        from core.paths import check_host, confine_paths, is_loopback

        check_host(host, allow_remote)
        self.remote = not is_loopback(host)
        confine_paths(self.remote)  # before the first request: a remote tab types specs too
        self.model, self.export_dir = model, Path(export_dir)
        self.scene_period_s, self.whatif_enabled = scene_period_s, whatif
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server.gui.configure_theme(control_width="medium", dark_mode=False, show_share_button=False)
        self.view = SceneView(self.server, face_budget=face_budget)
        self.worker = None
        self._previewed, self._preview_t = None, {}
        self._intended: tuple[str, list[int]] = ("", [])
        self._base_chunk: tuple = (None, None)  # (observation key, unsteered chunk) of the last preview
        gui = self.server.gui
        gui.main_panel.dock_left()
        gui.main_panel.set_width(330)
        self.ids = DomIds()
        self.controls = Controls(gui, model.info.n_vlm_layers, suite, task, init, seed, steps,
                                 on_state_change=self._spec_changed, ids=self.ids, check=self.check_spec)
        self.ids.attach(gui)
        live = gui.add_panel()
        with live.add_tab("Live"):
            self.whatif = WhatIfView(self.server, gui)
            self.whatif.random_controls.on_update(lambda _: self.preview())
            self.ids.name(self.whatif.random_controls, "vlalens-whatif-controls")
            self.metrics = MetricsPanel(gui)
            self.coact = CoactivationPanel(gui, on_pick=self._pick_sae)
            self.camera = CameraPanel(gui)
        live.dock_right()
        live.set_width(400)
        analyse = gui.add_panel()
        with analyse.add_tab("Vocabulary"):
            self.vocab = VocabPanel(gui, model, on_pick=self.controls.add)
        with analyse.add_tab("Effect"):
            self.effect = EffectPanel(gui, compute=self._effect, on_pick=self.controls.add, scan=self._scan,
                                      on_add=self._add_steer, tokens=self._tokens)
        with analyse.add_tab("Density"):
            self.density = DensityPanel(gui, model)
        with analyse.add_tab("Knows"):
            self.knows = KnowsPanel(gui)
        with analyse.add_tab("Direction"):
            self.direction = DirectionPanel(gui, model, on_add=self._add_steer, on_target=self._retarget)
            self.ids.name(self.direction.target, "vlalens-target-speed")
        analyse.dock_right()  # its own column between the 3D view and Live, folded to a rail until opened
        analyse.minimize()
        self.panels = dict(live=live, analyse=analyse)
        self._last_scene_t = 0.0
        self.scene_pushes = 0  # scene updates sent during rollouts (benchmark)
        self.worker = RolloutWorker(model, sim_factory)
        self.worker.on_sim.append(self._on_sim)
        self.last = None  # (Rollout, extras) of the latest finished rollout
        self.last_compare = None  # core Comparison of the latest compare (export writes the pair)
        self._frames: dict[str, list] = {}  # policy frames of the current experiment's rollouts, by id
        self.results_dir = self.export_dir / "results"  # compares and sweeps: a ResultStore (vlalens report/export)
        self._ghost_steps: dict = {}
        self._replay: Replay | None = None
        self._counter = 0
        self._stop_t, self.stop_latency_s = None, None
        self._status_lock = threading.RLock()
        self.done_event = threading.Event()  # set whenever a rollout job finishes (tests, benchmark)
        c = self.controls
        c.run.on_click(lambda _: self.run())
        c.stop.on_click(lambda _: self.stop())
        c.reset.on_click(lambda _: self.reset())
        c.compare.on_click(lambda _: self.compare())
        c.sweep.on_click(lambda _: self.sweep())
        c.export.on_click(lambda _: self.export())
        c.instruction.on_update(lambda _: self._instruction_changed())
        c.towards.on_click(lambda _: self.effect.steer_towards(c.towards.value))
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
        words = [object_word(o) for o in sim.graspables]
        self.controls.set_objects(words)
        self.effect.set_objects(words)
        self.camera.show(instruction=sim.instruction)
        self._status(f"ready · {sim.suite} task {sim.task} init {sim.init}: *{sim.instruction}*")
        self._previewed = None
        self.worker.side("warm", _warm)  # seconds of first-use work, done while idle (see _warm)
        self.preview()

    def _instruction_changed(self) -> None:
        """A typed or fetched instruction: the camera panel says it and the what-if paths follow it at once."""
        sim = self.worker.sim if self.worker is not None else None
        typed = self.controls.instruction.value.strip()
        self.camera.show(instruction=typed or (sim.task_instruction if sim is not None else ""))
        self.preview()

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
        try:
            meter = self.knows.meter()
            if meter is not None:
                check_meter_policy(meter, self.model)
        except (OSError, ValueError) as e:
            self._status(f"**failure meter:** {e}")
            return
        c.set_busy(True)
        self.done_event.clear()
        self.metrics.reset(meter=meter is not None)
        self._ghost_steps = poses_by_step(ghost_from.poses) if ghost_from is not None else {}
        self._step = 0
        execution = c.execution.value
        self._status(f"running {label} ({execution})…")
        steps = int(c.steps.value)

        def done(result, error):
            c.set_busy(False)
            if self._stop_t is not None:  # server-side stop latency: click received → rollout ended
                self.stop_latency_s, self._stop_t = time.perf_counter() - self._stop_t, None
            if error:
                self._status(f"**{label} {'stopped' if 'RolloutStopped' in error else 'failed'}:** {error}")
            else:
                ro, extras = result
                extras["seed"] = int(c.seed.value)
                self.last = result
                self.metrics.flush()
                self._replay = Replay(self.view, ro.poses)
                c.replay.max = max(1, self._replay.max_step)
                c.replay.value = self._replay.max_step
                why = "stopped" if ro.stopped else ("success" if ro.metrics["success"] else "done")
                if ro.metrics["success"] and ro.metrics.get("stop_at_success") is False:  # ran on past it
                    why += f" at step {int(ro.steps['success_so_far'].to_numpy().argmax())}, ran on"
                placed = ro.metrics.get("placed")
                rate = ro.metrics["steps"] / max(extras["wall_s"], 1e-9)
                stalls = f", {ro.metrics['async_stalls']} stalls" if "async_stalls" in ro.metrics else ""
                self._status(f"{label} {why}: {ro.metrics['steps']} steps in {extras['wall_s']:.1f} s "
                             f"({rate:.1f} steps/s, {execution}{stalls}) · spec `{ro.spec}`"
                             f" · placed: {object_word(placed) if placed else 'nothing'}"
                             + (f" · **note:** {ro.note}" if ro.note else ""))
                self._previewed = None
                self.preview()  # the what-if at the observation the rollout ended on
            self.done_event.set()
            if then is not None and not error and not result[0].stopped:
                then(result)

        self.worker.rollout(done=done, spec_fn=spec_fn or c.current_spec, steps=steps, seed=int(c.seed.value),
                            instruction=c.instruction.value.strip() or None, on_step=self._on_step, rollout_id=rid,
                            execution=execution, meter=meter, stop_at_success=bool(c.stop_at_success.value))

    def _on_step(self, rec, poses, frame, live) -> None:
        # Scene poses at most every scene_period_s (SceneView sends only the bodies that moved since the
        # last push, so a skipped step loses nothing); the last step of a rollout always goes out.
        now = time.perf_counter()
        if rec["final"] or now - self._last_scene_t >= self.scene_period_s:
            self._last_scene_t = now
            self.scene_pushes += 1
            self.view.push(poses)
            if self._ghost_steps:
                g = self._ghost_steps.get(rec["step"]) or self._ghost_steps.get(max(self._ghost_steps))
                self.view.push(g, ghost=True)
            self.controls.progress.value = 100.0 * (rec["step"] + 1) / max(1, int(self.controls.steps.value))
        self.metrics.add(rec, controller=live.controllers[0] if live.controllers else None)
        if rec["step"] == 0:
            self.camera.rollout_started()
        if frame is not None:
            self.camera.show(frame)  # under the latest map while the overlay is on
            if self.camera.due():  # in this (the worker's) thread: the map reads the steered model as it acts
                try:  # recording off, fire counts and the control step kept: the map is not the rollout's
                    with live.quiet(rec["step"]):
                        self.camera.show_saliency(self.model, self.worker.observation(), self.effect.metric.value,
                                                  rec["step"])
                except Exception as e:  # shown, and the rollout goes on
                    self.camera.caption_text(f"overlay failed: {html.escape(f'{type(e).__name__}: {e}')}")
            self.coact.update(live.latents(), self.intended(live.spec), live.spec)
        self._step = rec["step"] + 1

    def intended(self, spec: str | None) -> list[int]:
        """The features the spec means to move (a vector's own top features included), cached per spec."""
        if spec != self._intended[0]:
            with self.controls.lock:
                feats = self.controls.state.intended_features()
            self._intended = (spec or "", feats)
        return self._intended[1]

    def check_spec(self, spec: str) -> None:
        from core.steering.apply import check_spec

        check_spec(self.model, spec)

    # -- spec changes ------------------------------------------------------------------------------
    def _spec_changed(self, spec: str) -> None:
        self.ids.set_spec(spec)  # the URL follows the spec
        if getattr(self, "coact", None) is not None:
            self.coact.spec_changed(spec)  # bars of another spec are marked, of no SAE steer cleared
        if self.worker is not None and spec != self._previewed:
            self.preview(spec)

    def stop(self) -> None:
        """Stop what runs; the status then says what is true: "stopping…" until the job's own done
        line replaces it, or, with nothing running, the last line plus "nothing to stop"."""
        with self._status_lock:  # a job ending meanwhile writes its line after this, never before
            running = self.worker.running()
            if running:
                self._stop_t = time.perf_counter()
            dropped = self.worker.stop()
            if running:
                self.controls.status.content = "stopping…"
            else:
                last = self.controls.status.content.split(NOTHING_TO_STOP)[0]
                self.controls.status.content = last + NOTHING_TO_STOP
        for job in dropped:  # queued behind a load: never started, but their done lines still come
            if job.done is not None:
                job.done(None, "RolloutStopped: stopped before it started")

    def _add_steer(self, spec: str) -> None:
        """One more steer after the current ones (the direction tab's "add to steering")."""
        cur = self.controls.current_spec()
        self.controls.load_spec(spec if cur == "none" else f"{cur};{spec}")

    def _retarget(self, ratio: float) -> None:
        """The target-speed slider: every target: steer of the steering aims at `ratio` × its ref from the next
        chunk on (a running controller keeps its α: core.steering.live carries it over)."""
        from dataclasses import replace

        from core.steering.spec import format_spec, parse_spec

        steers = parse_spec(self.controls.current_spec())
        new = [replace(s, ratio=ratio) if s.kind == "target" else s for s in steers]
        if new != steers:
            self.controls.load_spec(format_spec(new))

    def _pick_sae(self, feature: str, alpha: float = 5.0) -> None:
        self.controls.add(feature, alpha)  # outside an SAE mode it joins as its own sae: steer

    def _status(self, text: str) -> None:
        with self._status_lock:
            self.controls.status.content = text

    def close(self) -> None:
        self.worker.shutdown()
        self.server.stop()
        if self.remote:
            from core.paths import confine_paths

            confine_paths(False)


def _warm(worker) -> None:
    """First-use costs paid while the worker is idle after a load, not on the first α move or at the end
    of the first rollout (where a stop would wait for it): the default SAE's load and the provenance
    hashes of the weights every rollout records (cached per file)."""
    from core.experiments.provenance import provenance
    from core.sae.intervene import steer_sae
    from core.steering.spec import SaeSteer

    provenance(worker.model, [])
    try:
        steer_sae(SaeSteer(layer=16, alpha=0.0))
    except (FileNotFoundError, OSError, ValueError):
        pass  # no default SAE for this model: SAE steers say so when applied


def serve(model, **kwargs) -> None:
    app = Dashboard(model, **kwargs)
    print(f"[vlalens] dashboard on http://{kwargs.get('host', '127.0.0.1')}:{app.server.get_port()}", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        app.close()
