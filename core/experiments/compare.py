"""Two small experiments the CLI, the dashboard and the tests share, both written into a ResultStore
(the same rows as `vlalens sweep`, so `vlalens report` and `vlalens export` read them like any sweep):

- compare: the unsteered baseline, then the steered rollout, from the same seed and init state;
  the metric deltas are steered − baseline. A pair is listed in DIR/compare.json for `vlalens export`
  (one side-by-side video per pair). With `control_draws` N, also N draws of the spec's matched random
  control (`matched_control`): rows of condition "control" with their draw, the steered row naming it
  as its control, so `vlalens report DIR` gives d vs random; the summary says where the steered
  metric falls among the controls'.
- the α-multiplier sweep: one spec with every α scaled by each multiplier (the dashboard's global ×),
  plus the baseline; rows have condition "multiplier" and the multiplier in the `alpha` column (the
  exact scaled spec is in `spec`), so the report's open/closed-ratio figure is ratio vs multiplier.

Both take `run(spec, rollout_id) -> Rollout` to run one rollout: by default `run_rollout` on the
given sim in this thread; the dashboard passes its own (live poses to the 3D view) and calls these
from its worker thread. Rollout ids hash what defines a rollout, as in sweeps: rerunning into the
same dir skips rollouts already there.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from core.experiments.store import ResultStore, results_row
from core.experiments.sweep import rollout_id

ROLLOUT_METRICS = ("mean_disp", "max_height", "open_ratio", "success", "steps")
MULTIPLIERS = (0.0, 0.5, 1.0, 2.0)
PAIRS_FILE = "compare.json"


def scale_spec(spec: str, multiplier: float) -> str:
    """`spec` with every α times `multiplier` (steers without one, e.g. prompts, unchanged)."""
    from core.steering.spec import format_spec, parse_spec

    if not isinstance(multiplier, (int, float)) or isinstance(multiplier, bool) or not math.isfinite(multiplier):
        raise ValueError(f"multiplier={multiplier!r} is invalid: expected a finite number")
    return format_spec([s.scaled(float(multiplier)) for s in parse_spec(spec)])


def metric_deltas(base: dict, steered: dict, keys=ROLLOUT_METRICS) -> dict:
    """steered − baseline per metric; None where either is missing or the difference is not finite
    (open_ratio is inf when the gripper never closed)."""
    out = {}
    for k in keys:
        try:
            d = float(steered[k]) - float(base[k])
        except (KeyError, TypeError, ValueError):
            d = None
        out[k] = d if d is not None and math.isfinite(d) else None
    return out


def jsonable(metrics: dict) -> dict:
    """Metrics as JSON values: numpy scalars to Python, inf/nan to None (JSON has neither)."""
    out = {}
    for k, v in metrics.items():
        if hasattr(v, "item"):
            v = v.item()
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out[k] = v
    return out


@dataclass
class Episode:
    """What a compare or a sweep holds fixed: the task, the init state, the seed, the horizon."""

    model: str
    suite: str
    task: int
    init: int
    seed: int = 0
    steps: int = 100
    instruction: str | None = None

    def rollout_id(self, spec: str, condition: str) -> str:
        return rollout_id(model=self.model, suite=self.suite, task=self.task, init=self.init, seed=self.seed,
                          spec=spec, condition=condition, horizon=self.steps, instruction=self.instruction)


@dataclass
class Comparison:
    spec: str
    episode: Episode
    base: object  # Rollout (None when read back from a store without rerunning)
    steered: object
    base_metrics: dict = field(default_factory=dict)
    steered_metrics: dict = field(default_factory=dict)
    ids: tuple[str, str] = ("", "")
    control_specs: list = field(default_factory=list)  # matched random controls, draw 0, 1, …
    control_metrics: list = field(default_factory=list)

    @property
    def deltas(self) -> dict:
        return metric_deltas(self.base_metrics, self.steered_metrics)

    def above_controls(self) -> dict:
        """Per metric: how many of the controls' values the steered one exceeds (k of N; None without
        controls or where a value is missing). One episode: a rank, not a statistic."""
        out = {}
        for k in ROLLOUT_METRICS:
            vals = [m.get(k) for m in self.control_metrics]
            s = self.steered_metrics.get(k)
            ok = self.control_metrics and s is not None and all(v is not None for v in vals)
            out[k] = int(sum(float(s) > float(v) for v in vals)) if ok else None
        return out

    def summary(self) -> dict:
        """JSON-ready: the episode, the metric sets and the deltas (what `vlalens compare --json` prints)."""
        e = self.episode
        return dict(spec=self.spec, model=e.model, suite=e.suite, task=e.task, init=e.init, seed=e.seed,
                    steps=e.steps, baseline_id=self.ids[0], steered_id=self.ids[1],
                    baseline=jsonable({k: self.base_metrics.get(k) for k in ROLLOUT_METRICS}),
                    steered=jsonable({k: self.steered_metrics.get(k) for k in ROLLOUT_METRICS}), deltas=self.deltas,
                    controls=[dict(spec=c, **jsonable({k: m.get(k) for k in ROLLOUT_METRICS}))
                              for c, m in zip(self.control_specs, self.control_metrics)],
                    steered_above_controls=self.above_controls() if self.control_metrics else {})


def episode_of(model, sim, init: int | None = None, seed: int = 0, steps: int = 100,
               instruction: str | None = None) -> Episode:
    return Episode(model.info.name, sim.suite, int(sim.task), int(sim.init if init is None else init), int(seed),
                   int(steps), instruction)


def _runner(model, sim, ep: Episode, record_poses: bool) -> Callable:
    from core.experiments.rollout import run_rollout

    def run(spec: str, rid: str):
        return run_rollout(model, sim, spec, steps=ep.steps, instruction=ep.instruction, seed=ep.seed, init=ep.init,
                           record_poses=record_poses, rollout_id=rid)
    return run


def rollout_row(ro, ep: Episode, condition: str, alpha: float | None = None) -> dict:
    """A results row (store.ROW_COLUMNS) for a finished rollout, as `vlalens sweep` writes it."""
    return results_row(ro.rollout_id, ep.model, ep.suite, ep.task, ep.init, ep.seed, ro.spec, alpha, condition,
                       rollout=ro)


def _check_stopped(ro, what: str) -> None:
    if getattr(ro, "stopped", False):
        from core.models.hooks import RolloutStopped

        raise RolloutStopped(f"{what} was stopped; nothing more was run")


def _write_pair(root: Path, entry: dict) -> None:
    path = root / PAIRS_FILE
    pairs = json.loads(path.read_text())["pairs"] if path.exists() else []
    pairs = [p for p in pairs if p["steered"] != entry["steered"]] + [entry]
    tmp = root / f".{PAIRS_FILE}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps({"pairs": pairs}, indent=2))
    os.replace(tmp, path)


def read_pairs(results_dir: str | Path) -> list[dict]:
    """The compare pairs recorded in a results dir: [{baseline, steered, spec, init, seed}]."""
    path = Path(results_dir) / PAIRS_FILE
    return json.loads(path.read_text())["pairs"] if path.exists() else []


def compare(model, sim, spec: str, init: int | None = None, seed: int = 0, steps: int = 100,
            instruction: str | None = None, out: str | Path | None = None, run: Callable | None = None,
            record_poses: bool = True, control_draws: int = 0) -> Comparison:
    """Baseline (no steering) then `spec`, same sim, init state and seed, then `control_draws` draws of
    its matched random control. With `out`, the rollouts go into that ResultStore (conditions
    "baseline", "steered", "control") and the pair into its compare.json."""
    from core.steering.spec import format_spec, matched_controls, parse_spec

    spec = format_spec(parse_spec(spec))  # canonical, and a bad spec fails before anything runs
    if spec == "none":
        raise ValueError("spec='none': compare needs a steer to compare with the baseline")
    control_specs = matched_controls(spec, control_draws)  # a spec without a control fails here
    ep = episode_of(model, sim, init, seed, steps, instruction)
    run = run or _runner(model, sim, ep, record_poses)
    store = ResultStore(out) if out is not None else None
    ids = (ep.rollout_id("none", "baseline"), ep.rollout_id(spec, "steered"))
    base = run("none", ids[0])
    _check_stopped(base, "the baseline")
    steered = run(spec, ids[1])
    _check_stopped(steered, "the steered rollout")
    controls = []
    for d, c in enumerate(control_specs):
        controls.append(run(c, ep.rollout_id(c, "control")))
        _check_stopped(controls[-1], f"control draw {d}")
    cmp = Comparison(spec, ep, base, steered, dict(base.metrics), dict(steered.metrics), ids, control_specs,
                     [dict(ro.metrics) for ro in controls])
    if store is not None:
        rows = [(base, rollout_row(base, ep, "baseline")),
                (steered, dict(rollout_row(steered, ep, "steered"), control="control" if controls else None))]
        rows += [(ro, dict(rollout_row(ro, ep, "control"), draw=d)) for d, ro in enumerate(controls)]
        for ro, row in rows:
            store.write(row, ro.steps, ro.poses)
        store.compact()
        _write_pair(store.root, dict(baseline=ids[0], steered=ids[1], spec=spec, init=ep.init, seed=ep.seed))
    return cmp


@dataclass
class MultiplierSweep:
    spec: str
    episode: Episode
    rows: list[dict]  # results rows: the baseline first, then one per multiplier
    ran: int = 0  # rollouts run (the others were already in the store)

    def table(self) -> list[dict]:
        """One entry per row: multiplier (None = baseline), spec, metrics, deltas vs the baseline."""
        base = self.rows[0]
        return [dict(multiplier=_multiplier(r["alpha"]), spec=r["spec"], metrics=jsonable({k: r[k] for k in ROLLOUT_METRICS}),
                     deltas=metric_deltas(base, r)) for r in self.rows]


def _multiplier(alpha) -> float | None:
    try:
        x = float(alpha)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(x) else x


def multiplier_sweep(model, sim, spec: str, multipliers=MULTIPLIERS, init: int | None = None, seed: int = 0,
                     steps: int = 100, instruction: str | None = None, out: str | Path | None = None,
                     run: Callable | None = None, on_row: Callable | None = None,
                     record_poses: bool = True) -> MultiplierSweep:
    """The baseline, then `spec` with its α scaled by each multiplier, same init and seed. Rows go
    into the ResultStore at `out` as they finish (a rerun skips those already there); `on_row(row)`
    after each."""
    from core.steering.spec import format_spec, parse_spec

    spec = format_spec(parse_spec(spec))
    mults = list(multipliers)
    if not mults or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) for x in mults):
        raise ValueError(f"multipliers={multipliers!r} is invalid: expected a non-empty list of finite numbers")
    if len(set(mults)) != len(mults):
        raise ValueError(f"multipliers={multipliers!r}: each multiplier may appear once")
    cells = [("baseline", "none", None)] + [("multiplier", scale_spec(spec, x), float(x)) for x in mults]
    ep = episode_of(model, sim, init, seed, steps, instruction)
    run = run or _runner(model, sim, ep, record_poses)
    store = ResultStore(out) if out is not None else None
    have = {}
    if store is not None and (df := store.rollouts()) is not None:
        ok = df[df["error"].isna()]
        have = {r["rollout_id"]: r for r in ok.to_dict("records")}
    rows, ran = [], 0
    for cond, cell_spec, alpha in cells:
        rid = ep.rollout_id(cell_spec, cond if alpha is None else f"{cond}x{alpha:g}")
        if rid in have:
            row = have[rid]
        else:
            ro = run(cell_spec, rid)
            _check_stopped(ro, f"the sweep's {cell_spec} rollout")
            row = rollout_row(ro, ep, cond, alpha)
            ran += 1
            if store is not None:
                store.write(row, ro.steps, ro.poses)
        rows.append(row)
        if on_row is not None:
            on_row(row)
    if store is not None:
        store.compact()
    return MultiplierSweep(spec, ep, rows, ran)
