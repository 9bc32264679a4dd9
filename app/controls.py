"""The control panel: run buttons, steering (→ one spec string, shown live), task settings.

Widgets live in `server.gui`, so every tab shows and edits the same state (one shared session); the
`SteeringState` behind them is guarded by a lock because viser runs plain callbacks in a thread pool.
Assigning a widget's value from Python runs its callbacks synchronously (viser 1.1), so `load_spec`
sets widgets with `sync` suspended and syncs once at the end: otherwise the first assignment's sync
would read the other, not yet assigned widgets back into the state (the old "typed SAE-vector spec
applies as none" bug).
"""

from __future__ import annotations

import html
import threading
from contextlib import contextmanager

from app.state import MODES, SteeringState, state_from_spec
from core.sim.libero import MAX_STEPS, SUITES

OWN_TASK = "task's own"
NO_OBJECT = "–"  # the steer-towards buttons before a scene is loaded

NO_VECTOR, DEFAULT_SAE = "–", "default for the layer"


def _vector_names() -> list[str]:
    from core.sae.saes import user_dir
    from core.sae.vector import VECTOR_DIRS

    dirs = [*VECTOR_DIRS, user_dir() / "vectors"]
    return sorted({f.stem for d in dirs if d.is_dir() for f in d.glob("*.safetensors")})


def _sae_names() -> list[str]:
    from core.sae.saes import list_saes

    return [s["name"] for s in list_saes()]


class Controls:
    def __init__(self, gui, n_layers: int, suite: str, task: int, init: int, seed: int, steps: int,
                 on_state_change=None, ids=None, check=None):
        self.gui, self.lock = gui, threading.Lock()
        self.check = check  # check(spec) raises naming the bad value: the model-side checks the CLI makes
        self.state = SteeringState(layer=min(16, n_layers - 1))
        self.on_state_change = on_state_change  # on_state_change(spec) after every sync
        self.ids = ids  # DomIds: stable element ids for tests and the URL bridge
        self._alpha_handles: dict[str, object] = {}
        self._loading = False
        self._applying_lock = threading.Lock()  # one apply at a time, whichever tab clicked
        with gui.add_folder("Run"):
            self.run = gui.add_button("run", color="green")
            self.stop = gui.add_button("stop", color="red")
            self.compare = gui.add_button("compare", hint="baseline then steered, same seed and init")
            self.execution = gui.add_dropdown(
                "execution", options=("sync", "async"), initial_value="sync",
                hint="sync: compute a chunk, then execute it (every study's, reproducible); async: compute the next "
                     "chunk while this one executes (LeRobot's asynchronous inference: a higher live rate, not "
                     "reproducible bit for bit)")
            self.progress = gui.add_progress_bar(0.0)
            self.status = gui.add_markdown("loading…")
        with gui.add_folder("Steering"):
            self.spec = gui.add_text("spec", initial_value="none", hint="the CLI's grammar; edit and press 'apply spec'")
            self.apply_spec = gui.add_button("apply spec")
            self.error = gui.add_html(_error_html(""))  # refusals show here, at the spec box
            self.working = gui.add_html(_working_html(""))  # what a slow apply is doing (first-use builds)
            self.mode = gui.add_dropdown("mode", options=list(MODES), initial_value=self.state.mode)
            self.vector = gui.add_dropdown("SAE vector", options=[NO_VECTOR, *_vector_names()], initial_value=NO_VECTOR)
            self.vector_alpha = gui.add_slider("vector α", min=-32.0, max=32.0, step=0.5, initial_value=4.0)
            self.sae = gui.add_dropdown("SAE", options=[DEFAULT_SAE, *_sae_names()], initial_value=DEFAULT_SAE)
            self.layer = gui.add_slider("SAE layer", min=0, max=n_layers - 1, step=1, initial_value=self.state.layer)
            self.feature = gui.add_text("feature", initial_value="L25:1187-",
                                        hint="L25:1187 (+ side), L25:1187- (− side) or F345 (SAE feature)")
            self.add_feature = gui.add_button("add feature")
            self.clear = gui.add_button("clear features")
            self.alpha_folder = gui.add_folder("α per feature")
            self.multiplier = gui.add_slider("global ×", min=-3.0, max=3.0, step=0.1, initial_value=1.0)
            self.prompt = gui.add_text("prompt prefix", initial_value="", hint='prompt steer, e.g. "move fast, "')
            self.windowed = gui.add_checkbox("temporal window", initial_value=False)
            self.win = gui.add_vector2("steps a..b", initial_value=(0, 50), step=1)
        with gui.add_folder("Task", expand_by_default=False):
            self.suite = gui.add_dropdown("suite", options=list(SUITES), initial_value=suite)
            self.task = gui.add_number("task", initial_value=task, min=0, max=99, step=1)
            self.init = gui.add_number("init", initial_value=init, min=0, max=499, step=1)
            self.seed = gui.add_number("seed", initial_value=seed, min=0, max=2**31 - 1, step=1)
            self.steps = gui.add_number("steps", initial_value=steps, min=1, max=MAX_STEPS, step=1)
            self.stop_at_success = gui.add_checkbox("stop at success", initial_value=True,
                                                    hint="off: run all the steps (a demo that runs until stopped)")
            self.instruction = gui.add_text("instruction", initial_value="", hint="empty = the task's own")
            # One click names an object of the scene (set_objects fills it once a task is loaded).
            self.fetch = gui.add_button_group("fetch", options=(OWN_TASK,),
                                              hint="set the instruction to pick up this object of the scene")
            self.fetch.on_click(lambda _: self.name_object(self.fetch.value))
            # Steer towards an object: the Effect tab's scan of its toward:OBJ direction, best layer added.
            self.towards = gui.add_button_group("steer towards", options=(NO_OBJECT,),
                                                hint="build the direction towards this object at this frame, scan "
                                                     "its layers and add the best one (the Effect tab shows it)")
            self.reset = gui.add_button("reset")
        with gui.add_folder("Replay, sweep, export", expand_by_default=False):
            self.replay = gui.add_slider("replay step", min=0, max=1, step=1, initial_value=0, disabled=True)
            self.ghost = gui.add_checkbox("compare as ghost", initial_value=True)
            self.sweep = gui.add_button("sweep")
            self.export = gui.add_button("export")
            self.report = gui.add_html("")
        if ids is not None:
            ids.name(self.spec, "vlalens-spec")
            ids.name(self.feature, "vlalens-feature")
            ids.name(self.prompt, "vlalens-prompt")
            ids.name(self.multiplier, "vlalens-multiplier")
            ids.name(self.vector_alpha, "vlalens-vector-alpha")
            ids.name(self.stop_at_success, "vlalens-stop-at-success")

        for h in (self.mode, self.layer, self.vector, self.vector_alpha, self.sae, self.multiplier, self.windowed,
                  self.win, self.prompt):
            h.on_update(lambda _: self.sync())
        self.add_feature.on_click(lambda _: self.add(self.feature.value))
        self.clear.on_click(lambda _: self._clear())
        self.apply_spec.on_click(lambda _: self.load_spec(self.spec.value))
        self.sync()

    # -- state ------------------------------------------------------------------------------------
    def sync(self) -> None:
        """Widgets → state → spec string (shown); never raises into viser."""
        if self._loading:
            return
        with self.lock:
            st = self.state
            try:
                st.set_mode(self.mode.value)
            except ValueError as e:
                self.say(str(e))
            st.layer = int(self.layer.value)
            st.vector = "" if self.vector.value == NO_VECTOR else self.vector.value
            st.sae = "" if self.sae.value == DEFAULT_SAE else self.sae.value
            st.vector_alpha, st.multiplier = float(self.vector_alpha.value), float(self.multiplier.value)
            a, b = (int(x) for x in self.win.value)
            st.window = (a, b) if self.windowed.value and a <= b else None
            st.prompt = self.prompt.value
            for key, h in self._alpha_handles.items():
                if key in st.features:
                    st.features[key] = float(h.value)
                elif key.startswith("#"):
                    i = int(key[1:])
                    if i < len(st.extras):
                        st.extras[i] = st.extras[i].with_alpha(float(h.value))
            spec = st.spec()
            keys = self._alpha_keys()
        if set(self._alpha_handles) != set(keys):
            self._rebuild_alphas()
        sae_mode = self.mode.value.startswith("SAE")
        self.vector.visible = self.vector_alpha.visible = self.mode.value == "SAE vector"
        self.layer.visible = self.sae.visible = sae_mode
        self.spec.value = spec
        if self.on_state_change:
            self.on_state_change(spec)

    def _alpha_keys(self) -> list[str]:
        """One α slider per feature and per whole extra steer that has an α (`#i` = extras[i])."""
        st = self.state
        return list(st.features) + [f"#{i}" for i, s in enumerate(st.extras) if s.alpha is not None]

    def current_spec(self) -> str:
        with self.lock:
            return self.state.spec()

    def baseline_spec(self) -> str:
        return "none"

    def add(self, ref: str, alpha: float = 5.0) -> None:
        """Add one neuron or SAE feature; refused (state unchanged) if the model cannot run the result."""
        with self.lock:
            st = self.state
            before = (dict(st.features), list(st.extras))
            try:
                st.add_feature(ref, alpha)
                self._check(st.spec())
            except (ValueError, IndexError, KeyError, OSError) as e:
                st.features, st.extras = before
                self.say(f"{ref.strip()!r} not added: {e}")
                return
        self.say("")
        self._rebuild_alphas()
        self.sync()

    def _check(self, spec: str) -> None:
        if self.check is not None:
            self.check(spec)

    def say(self, message: str) -> None:
        """One line under the spec box ("" clears it)."""
        self.error.content = _error_html(message)

    def _clear(self) -> None:
        with self.lock:
            self.state.features.clear()
            self.state.extras.clear()
        self._rebuild_alphas()
        self.sync()

    def load_spec(self, spec: str) -> bool:
        """A typed spec string → state and widgets (same grammar as the CLI); every kind applies. A spec
        the parser or the model refuses (`check`: a layer, neuron, feature, SAE dir or vector file the
        CLI would refuse) leaves the steering as it was and says why under the spec box. While it applies
        (a concept's first use projects every value vector: minutes) the box and the button are disabled,
        so nothing typed meanwhile mixes with it, and a line under the box says what is being built."""
        if not self._applying_lock.acquire(blocking=False):
            self.say(f"not applied: another spec is still being applied · {spec!r} was not read")
            return False
        try:
            with self._applying(spec):
                try:
                    st = state_from_spec(spec)
                    self._check(st.spec())
                except (ValueError, IndexError, KeyError, OSError) as e:
                    self.say(f"not applied: {e} · the steering stays {self.current_spec()!r}")
                    return False
                self.say("")
                self._set_state(st)
            return True
        finally:
            self._applying_lock.release()

    @contextmanager
    def _applying(self, spec: str):
        from core.progress import listen

        def hear(what: str, done: int, total: int) -> None:
            self.working.content = _working_html(f"applying {spec!r}: {what} · {done}/{total}")

        self.spec.disabled = self.apply_spec.disabled = True
        self.working.content = _working_html(f"applying {spec!r}…")
        try:
            with listen(hear):
                yield
        finally:
            self.working.content = _working_html("")
            self.spec.disabled = self.apply_spec.disabled = False

    def _set_state(self, st: SteeringState) -> None:
        vec = st.vector or NO_VECTOR
        if vec not in self.vector.options:  # a path or a vector saved after start-up
            self.vector.options = [*self.vector.options, vec]
        sae = st.sae or DEFAULT_SAE
        if sae not in self.sae.options:
            self.sae.options = [*self.sae.options, sae]
        self._loading = True
        try:
            with self.lock:
                self.state = st
            self.mode.value, self.multiplier.value, self.prompt.value = st.mode, 1.0, st.prompt
            self.layer.value, self.vector.value, self.sae.value = st.layer, vec, sae
            self.vector_alpha.value = st.vector_alpha
            self.windowed.value = st.window is not None
            if st.window:
                self.win.value = st.window
        finally:
            self._loading = False
        self._rebuild_alphas()
        self.sync()

    def _rebuild_alphas(self) -> None:
        for h in self._alpha_handles.values():
            h.remove()
        self._alpha_handles = {}
        with self.lock:
            st = self.state
            items = [(k, st.features[k] if k in st.features else st.extras[int(k[1:])].alpha,
                      k if k in st.features else st.extras[int(k[1:])].format()) for k in self._alpha_keys()]
        with self.alpha_folder:
            for key, alpha, label in items:
                lim = max(20.0, abs(float(alpha)))
                h = self.gui.add_slider(f"α {label.split('@')[0]}", min=-lim, max=lim, step=0.5, initial_value=float(alpha))
                h.on_update(lambda _: self.sync())
                self._alpha_handles[key] = h
                if self.ids is not None:
                    self.ids.name(h, "vlalens-alpha-" + "".join(c if c.isalnum() else "-" for c in key.lstrip("#")))

    def sim_params(self) -> dict:
        return dict(suite=self.suite.value, task=int(self.task.value), init=int(self.init.value),
                    seed=int(self.seed.value))

    def set_objects(self, words: list[str]) -> None:
        """The scene's graspable objects (their instruction words) as the fetch and steer-towards buttons."""
        self.fetch.options = (OWN_TASK, *words)
        self.towards.options = tuple(words) or (NO_OBJECT,)

    def name_object(self, word: str) -> None:
        """The instruction that fetches `word` (OWN_TASK: the task's own instruction)."""
        from core.sim.objects import pick_and_place

        self.instruction.value = "" if word == OWN_TASK else pick_and_place(word)

    def set_busy(self, busy: bool) -> None:
        for h in (self.run, self.compare, self.sweep, self.reset):
            h.disabled = busy
        self.replay.disabled = busy


def _working_html(message: str) -> str:
    text = html.escape(message)
    return f"<div id='vlalens-spec-working' style='color:#5c5f66;font-size:12px;overflow-wrap:anywhere'>{text}</div>"


def _error_html(message: str) -> str:
    text = f"<b>{html.escape(message)}</b>" if message else ""
    return f"<div id='vlalens-spec-error' style='color:#c92a2a;font-size:12px;overflow-wrap:anywhere'>{text}</div>"
