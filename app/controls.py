"""The control panel: task, instruction, steering (→ one spec string, shown live), action buttons.

Widgets live in `server.gui`, so every tab shows and edits the same state (one shared session); the
`SteeringState` behind them is guarded by a lock because viser runs plain callbacks in a thread pool.
"""

from __future__ import annotations

import threading

from app.state import MODES, SteeringState, state_from_spec
from core.sim.libero import SUITES


class Controls:
    def __init__(self, gui, n_layers: int, suite: str, task: int, init: int, seed: int, steps: int,
                 on_state_change=None):
        self.gui, self.lock = gui, threading.Lock()
        self.state = SteeringState(layer=min(16, n_layers - 1))
        self.on_state_change = on_state_change
        self._alpha_handles: dict[str, object] = {}
        with gui.add_folder("Task"):
            self.suite = gui.add_dropdown("suite", options=list(SUITES), initial_value=suite)
            self.task = gui.add_number("task", initial_value=task, min=0, max=99, step=1)
            self.init = gui.add_number("init", initial_value=init, min=0, max=499, step=1)
            self.seed = gui.add_number("seed", initial_value=seed, min=0, max=2**31 - 1, step=1)
            self.steps = gui.add_number("steps", initial_value=steps, min=1, max=990, step=1)
            self.instruction = gui.add_text("instruction", initial_value="", hint="empty = the task's own")
            self.prompt = gui.add_text("prompt prefix", initial_value="", hint='prompt steer, e.g. "move fast, "')
        with gui.add_folder("Steering"):
            self.mode = gui.add_dropdown("mode", options=list(MODES), initial_value=self.state.mode)
            self.layer = gui.add_slider("SAE layer", min=0, max=n_layers - 1, step=1, initial_value=self.state.layer)
            self.feature = gui.add_text("feature", initial_value="L25:1187", hint="L25:1187 (neuron) or F345 (SAE)")
            self.add_feature = gui.add_button("add feature")
            self.clear = gui.add_button("clear features")
            self.alpha_folder = gui.add_folder("α per feature")
            self.vector = gui.add_text("SAE vector", initial_value="", hint="name or path (SAE vector mode)")
            self.vector_alpha = gui.add_slider("vector α", min=-20.0, max=20.0, step=0.5, initial_value=4.0)
            self.multiplier = gui.add_slider("global ×", min=-3.0, max=3.0, step=0.1, initial_value=1.0)
            self.windowed = gui.add_checkbox("temporal window", initial_value=False)
            self.win = gui.add_vector2("steps a..b", initial_value=(0, 50), step=1)
            self.spec = gui.add_text("spec", initial_value="none", hint="edit and press 'apply spec'")
            self.apply_spec = gui.add_button("apply spec")
            self.error = gui.add_markdown("")
        with gui.add_folder("Run"):
            self.run = gui.add_button("run", color="green")
            self.stop = gui.add_button("stop", color="red")
            self.reset = gui.add_button("reset")
            self.compare = gui.add_button("compare")
            self.ghost = gui.add_checkbox("compare as ghost", initial_value=True)
            self.sweep = gui.add_button("sweep")
            self.export = gui.add_button("export")
            self.progress = gui.add_progress_bar(0.0)
            self.status = gui.add_markdown("loading…")
            self.replay = gui.add_slider("replay step", min=0, max=1, step=1, initial_value=0, disabled=True)
            self.report = gui.add_html("")

        for h in (self.mode, self.layer, self.vector, self.vector_alpha, self.multiplier, self.windowed, self.win,
                  self.prompt):
            h.on_update(lambda _: self.sync())
        self.add_feature.on_click(lambda _: self.add(self.feature.value))
        self.clear.on_click(lambda _: self._clear())
        self.apply_spec.on_click(lambda _: self.load_spec(self.spec.value))
        self.sync()

    # -- state ------------------------------------------------------------------------------------
    def sync(self) -> None:
        """Widgets → state → spec string (shown); never raises into viser."""
        with self.lock:
            st = self.state
            try:
                st.set_mode(self.mode.value)
            except ValueError as e:
                self.error.content = f"**{e}**"
            st.layer, st.vector = int(self.layer.value), self.vector.value.strip()
            st.vector_alpha, st.multiplier = float(self.vector_alpha.value), float(self.multiplier.value)
            a, b = (int(x) for x in self.win.value)
            st.window = (a, b) if self.windowed.value and a < b else None
            st.prompt = self.prompt.value
            for key, h in self._alpha_handles.items():
                if key in st.features:
                    st.features[key] = float(h.value)
            spec = st.spec()
        if set(self._alpha_handles) != set(self.state.features):
            self._rebuild_alphas()
        self.spec.value = spec
        if self.on_state_change:
            self.on_state_change(spec)

    def current_spec(self) -> str:
        with self.lock:
            return self.state.spec()

    def baseline_spec(self) -> str:
        return "none"

    def add(self, ref: str, alpha: float = 5.0) -> None:
        with self.lock:
            try:
                self.state.add_feature(ref, alpha)
                self.error.content = ""
            except ValueError as e:
                self.error.content = f"**{e}**"
                return
        self._rebuild_alphas()
        self.sync()

    def _clear(self) -> None:
        with self.lock:
            self.state.features.clear()
        self._rebuild_alphas()
        self.sync()

    def load_spec(self, spec: str) -> None:
        """A typed spec string → widgets (same grammar as the CLI)."""
        try:
            st = state_from_spec(spec)
        except ValueError as e:
            self.error.content = f"**{e}**"
            return
        self.error.content = ""
        with self.lock:
            st.multiplier = 1.0
            self.state = st
        self.mode.value, self.multiplier.value, self.prompt.value = st.mode, 1.0, st.prompt
        if st.mode.startswith("SAE"):
            self.layer.value, self.vector.value, self.vector_alpha.value = st.layer, st.vector, st.vector_alpha
        self.windowed.value = st.window is not None
        if st.window:
            self.win.value = st.window
        self._rebuild_alphas()
        self.sync()

    def _rebuild_alphas(self) -> None:
        for h in self._alpha_handles.values():
            h.remove()
        self._alpha_handles = {}
        with self.lock:
            items = list(self.state.features.items())
        with self.alpha_folder:
            for key, alpha in items:
                h = self.gui.add_slider(f"α {key}", min=-20.0, max=20.0, step=0.5, initial_value=float(alpha))
                h.on_update(lambda _: self.sync())
                self._alpha_handles[key] = h

    def sim_params(self) -> dict:
        return dict(suite=self.suite.value, task=int(self.task.value), init=int(self.init.value),
                    seed=int(self.seed.value))

    def set_busy(self, busy: bool) -> None:
        for h in (self.run, self.compare, self.sweep, self.reset):
            h.disabled = busy
        self.replay.disabled = busy
