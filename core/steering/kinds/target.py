"""`target:` — steer to a target speed: a feedback controller that sets the α of another steer once per
action chunk.

    target:0.7(dir:L1:v=fast_slow@-5[pos=text])
        drive the arm at 0.7 x the speed it would have had unsteered, chunk by chunk; the inner steer's α
        (here −5, e.g. read off `direction scan`'s effect curve) is the feed-forward start
    target:1.3(dir:L1:v=fast_slow@0[pos=text])[ref=5.2]
        drive the arm at 1.3 x a fixed 5.2 mm/step (e.g. a baseline cell's mean_disp in mm)
    options: ref=<mm/step>, gain=<α per unit log error> (default 10), max=<|α| bound> (default 20)

Without ref (the *twin* reference) the controller computes, at every chunk start, the chunk's unsteered
twin: the same observation, the same start noise, this steer's hooks off (any other steer of the spec on).
At the next chunk start it compares the steps just executed with their twin, in commanded translation
(mean ‖action[:3]‖ per step), r = executed ÷ twin, so a grasp the policy itself slows down for is no
"too slow" error. α moves by a Newton step on the log error, its gain 1/slope from the measured slope
ln r ÷ α (the median of the chunks so far, kept within [gain/4, 4·gain]; `gain` until one is measured):

    α ← clip(α + g · clip(ln(ratio / r), −1, 1), −max, max)

Chunks whose twin barely moves (‖action[:3]‖ < TWIN_FLOOR) hold α: their ratio is noise. The twin costs a
second pass of the model per chunk.

With ref= it is an integral controller on the measured end-effector speed s (mm per step since the last
chunk), g = gain fixed:

    α ← clip(α + gain · clip(ln(ratio · ref / max(s, ref/20)), −1, 1), −max, max)

Either way the log error makes a 2x too slow arm and a 2x too fast one move α by the same amount, and +α
must be the fast side of the inner steer (a `dir:` built with the speed contrast is). The controlled α of
every step is the step table's `alpha` column; the rollout's metrics gain `tracking_error` (mean
|r ÷ ratio − 1|, or |s ÷ (ratio · ref) − 1|, over the chunks after the first), `alpha_mean`, `alpha_final`,
`target_speed` (ratio · ref; null with the twin) and `out_of_reach`: the controller ended pinned at its
bound, still pushing the same way, for the last REACH_CHUNKS chunks: the inner steer cannot drive the arm
to the target (a target faster than the arm goes, say), so its tracking error measures the lever, not the
controller. Any steer with an α can be inside, its matched control too: `control(d)` wraps the inner's
control."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import ClassVar

import numpy as np

from core.steering.grammar import SpecError, format_alpha, parse_alpha, split_options
from core.steering.registry import Steer, register_steer

DEFAULT_GAIN, DEFAULT_MAX = 10.0, 20.0
REACH_CHUNKS = 3  # chunks pinned at the bound in a row, still pushing, before a target reads as out of reach
TWIN_FLOOR = 0.02  # commanded translation per step (action units) below which a twin's speed ratio is noise
MIN_SLOPE_ALPHA = 1.0  # |α| below which ln r ÷ α is too noisy to measure the slope from


class _State:
    """What the controller changes while a rollout runs (the steer itself is a frozen value)."""

    def __init__(self):
        self.model, self.alpha, self.fns, self.last = None, 0.0, {}, None
        self.chunks: list[dict] = []  # step, speed, error, alpha set for the next chunk, pinned
        self.twin_xyz: np.ndarray | None = None  # [chunk, 3] the last chunk's twin's translation (twin reference)
        self.slopes: list[float] = []  # ln r ÷ α measured so far (twin reference)


@register_steer
@dataclass(frozen=True)
class TargetSteer(Steer):
    ratio: float
    inner: Steer
    ref: float | None = None  # a fixed unsteered speed, mm per control step; None: each chunk's unsteered twin
    gain: float = DEFAULT_GAIN
    bound: float = DEFAULT_MAX
    state: _State = field(default_factory=_State, init=False, compare=False, repr=False)

    kind: ClassVar[str] = "target"
    words: ClassVar[tuple[str, ...]] = ("target",)
    example: ClassVar[str] = "target:0.7(dir:L1:v=fast_slow@-5[pos=text])"
    alpha: ClassVar[None] = None

    @classmethod
    def parse(cls, word: str, body: str, text: str) -> TargetSteer:
        from core.steering.spec import parse_spec

        body, opts = split_options(body, text, {"ref", "gain", "max"}) if body.endswith("]") else (body, {})
        head, sep, rest = body.partition("(")
        if not sep or not rest.endswith(")"):
            raise SpecError(f"{text!r}: expected target:<ratio>(<steer with an alpha>)[ref=<mm/step>,gain=,max=] "
                            f"(options optional), e.g. {cls.example}")
        ratio = parse_alpha(head, text)
        inner = parse_spec(rest[:-1])
        if len(inner) != 1 or inner[0].alpha is None or isinstance(inner[0], TargetSteer):
            raise SpecError(f"{text!r}: the controlled steer must be one steer with an alpha (dir:, clamp:, sae:, ...)")
        values = {k: parse_alpha(opts[k], text) for k in ("ref", "gain", "max") if k in opts}
        steer = cls(ratio, inner[0], values.get("ref"), values.get("gain", DEFAULT_GAIN), values.get("max", DEFAULT_MAX))
        steer.check()
        return steer

    def check(self) -> None:
        for what, v, ok in (("ratio", self.ratio, self.ratio > 0), ("ref", self.ref, self.ref is None or self.ref > 0),
                            ("gain", self.gain, self.gain >= 0), ("max", self.bound, self.bound > 0)):
            if not ok:
                raise SpecError(f"{self.format()!r}: {what}={v} is invalid: expected {'>= 0' if what == 'gain' else '> 0'}")
        if abs(self.inner.alpha) > self.bound:
            raise SpecError(f"{self.format()!r}: the start alpha {self.inner.alpha} lies outside ±max={self.bound}")

    def format(self) -> str:
        opts = [f"ref={format_alpha(self.ref)}"] if self.ref is not None else []
        opts += [f"gain={format_alpha(self.gain)}"] if self.gain != DEFAULT_GAIN else []
        opts += [f"max={format_alpha(self.bound)}"] if self.bound != DEFAULT_MAX else []
        return f"target:{format_alpha(self.ratio)}({self.inner.format()})" + (f"[{','.join(opts)}]" if opts else "")

    # ----- the steer contract ------------------------------------------------------------------
    @property
    def drawable(self) -> bool:
        return self.inner.drawable

    def with_draw(self, draw: int) -> TargetSteer:
        return replace(self, inner=self.inner.with_draw(draw))

    def control(self, draw: int = 0):
        c = self.inner.control(draw)
        return None if c is None else replace(self, inner=c)

    def resolve(self, model) -> TargetSteer:
        return replace(self, inner=self.inner.resolve(model))  # and a fresh controller state

    def files(self) -> dict[str, list]:
        return self.inner.files()

    def validate(self, model) -> None:
        self.check()
        self.inner.validate(model)

    def hooks(self, model, record: bool = False) -> list:
        """One dispatching hook per point the inner steer edits, running the inner steer's hooks at the
        current α (rebuilt when the controller changes it)."""
        from core.models.hooks import run_hooks

        self.validate(model)
        st = self.state
        st.model, st.alpha, st.last, st.chunks = model, float(self.inner.alpha), None, []
        st.twin_xyz, st.slopes = None, []
        self._rebuild()

        def dispatch(name):
            return lambda act, ctx: run_hooks(st.fns.get(name, []), act, ctx)

        names = list(dict.fromkeys(st.fns))
        return [(n, dispatch(n)) for n in names]

    def _rebuild(self) -> None:
        st = self.state
        fns: dict[str, list] = {}
        for name, fn in self.inner.with_alpha(st.alpha).hooks(st.model):
            fns.setdefault(name, []).append(fn)
        st.fns = fns

    # ----- the controller ----------------------------------------------------------------------
    @property
    def alpha_now(self) -> float:
        return self.state.alpha

    def controls_same(self, other) -> bool:
        """Whether `other` is a target: steer controlling the same inner steer as this one, up to its α."""
        return type(other) is type(self) and other.inner.with_alpha(0.0) == self.inner.with_alpha(0.0)

    def carry_from(self, old: TargetSteer) -> bool:
        """Continue `old`'s controller (its α and measurement window) when this steer controls the same
        inner steer, up to its α, after a new target or gain: a live target change moves the goal, it does
        not restart the controller. Call after hooks(); returns whether it carried."""
        if not self.controls_same(old) or old.state.model is None or self.state.model is None:
            return False
        a = float(np.clip(old.state.alpha, -self.bound, self.bound))
        self.state.alpha, self.state.last, self.state.chunks = a, old.state.last, list(old.state.chunks)
        if self.twin:  # from a fixed ref there is no twin of the running chunk: measure from the next one on
            self.state.twin_xyz, self.state.slopes = old.state.twin_xyz, list(old.state.slopes)
            if not old.twin:
                self.state.last = None
        self._rebuild()
        return True

    @property
    def twin(self) -> bool:
        """Whether the reference is each chunk's unsteered twin (no ref=): the rollout then calls twin_chunk."""
        return self.ref is None

    def twin_chunk(self, model, obs: dict, step: int, noise) -> None:
        """The chunk that starts at `step` with this steer's hooks off, from the same observation and start
        noise as the one that runs (the rollout passes both); kept for the next on_chunk."""
        st = self.state
        fns, st.fns = st.fns, {}
        try:
            chunk = model.predict_chunk(obs, step, noise=noise)
        finally:
            st.fns = fns
        st.twin_xyz = np.asarray(chunk, dtype=np.float64).reshape(-1, chunk.shape[-1])[:, :3]

    def on_chunk(self, step: int, eef: list, actions: list | None = None) -> None:
        """Called by the rollout before the chunk that starts at `step`; eef[j] is the position before step j,
        actions[j] the action executed at step j (the twin reference compares those with their twin)."""
        st = self.state
        if st.last is not None and step > st.last:
            seg = np.asarray(eef[st.last: step + 1], dtype=np.float64)
            speed = 1000.0 * float(np.linalg.norm(np.diff(seg, axis=0), axis=1).mean())
            if self.twin:
                done = np.asarray(actions[st.last: step], dtype=np.float64)[:, :3]
                twin = st.twin_xyz[: len(done)] if st.twin_xyz is not None else None
                if twin is None or len(twin) < len(done):
                    raise RuntimeError(f"target: chunk at step {st.last} ran {len(done)} steps without their twin "
                                       f"({0 if twin is None else len(twin)} twin steps): call twin_chunk at each chunk start")
                self._twin_update(step, speed, np.linalg.norm(done, axis=1).mean(), np.linalg.norm(twin, axis=1).mean())
            else:
                goal = self.ratio * self.ref
                err = float(np.clip(math.log(goal / max(speed, self.ref / 20)), -1.0, 1.0))
                self._step(step, speed, speed / goal - 1, self.gain * err, err)
        st.last = step

    def _twin_update(self, step: int, speed: float, done: float, twin: float) -> None:
        st = self.state
        if twin < TWIN_FLOOR:  # the policy itself nearly stands: the ratio is noise, α holds
            st.chunks.append(dict(step=step, speed=speed, error=float("nan"), alpha=st.alpha, pinned=False))
            return
        r = max(done, twin / 20) / twin
        before = st.alpha
        if abs(before) >= MIN_SLOPE_ALPHA and math.log(r) / before > 0:
            st.slopes.append(math.log(r) / before)
        gain = self.gain if not st.slopes else float(np.clip(1 / np.median(st.slopes), self.gain / 4, 4 * self.gain))
        err = float(np.clip(math.log(self.ratio / r), -1.0, 1.0))
        self._step(step, speed, r / self.ratio - 1, gain * err, err, ratio=r, gain=gain)

    def _step(self, step: int, speed: float, error: float, delta: float, err: float, **measured) -> None:
        """α moved by `delta` within its bound; the chunk's record (`measured`: what the twin reference adds)."""
        st = self.state
        st.alpha = float(np.clip(st.alpha + delta, -self.bound, self.bound))
        pinned = abs(st.alpha) == self.bound and err * st.alpha > 0  # the bound holds it back
        st.chunks.append(dict(step=step, speed=speed, error=error, alpha=st.alpha, pinned=pinned, **measured))
        self._rebuild()

    @property
    def out_of_reach(self) -> bool:
        """The last REACH_CHUNKS chunks ended with α pinned at its bound and the error still pushing past it."""
        last = self.state.chunks[-REACH_CHUNKS:]
        return len(last) == REACH_CHUNKS and all(x["pinned"] for x in last)

    def summary(self) -> dict:
        c = self.state.chunks
        errors = [abs(x["error"]) for x in c if not math.isnan(x["error"])]
        return dict(tracking_error=float(np.mean(errors)) if errors else float("nan"),
                    alpha_mean=float(np.mean([x["alpha"] for x in c])) if c else self.state.alpha,
                    alpha_final=self.state.alpha, out_of_reach=self.out_of_reach,
                    target_speed=self.ratio * self.ref if self.ref is not None else float("nan"))


def as_running(steers: list, controllers: list) -> list:
    """Each target: steer as its inner steer at the α that a running controller of the same inner steer (one of
    `controllers`) has reached, else at its start α: what the next chunk runs (the what-if previews that)."""
    out = []
    for s in steers:
        if isinstance(s, TargetSteer):
            live = next((c for c in controllers if s.controls_same(c)), None)
            s = s.inner.with_alpha(live.alpha_now if live is not None else s.inner.alpha)
        out.append(s)
    return out

