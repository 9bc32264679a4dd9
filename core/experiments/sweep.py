"""Sweeps: a YAML file → a deterministic list of rollouts → Ray actors → an append-only parquet store.

Sweep file (every key checked; see assets/sweeps/*.yaml):
    model: embedded            # hub id or checkpoint dir otherwise
    device: cpu
    horizon: 300               # control steps per rollout (stops early on success)
    seeds: [42]                # rollout seeds
    tasks: [{suite: libero_10, task: 0, inits: 10}]   # inits: a list or N (= 0..N-1)
    # or, one episode set per object an instruction names (its {object}; default the plain pick-and-place one):
    #   tasks: [{suite: libero_object, task: 0, inits: 10, objects: [milk, butter],
    #            instruction: "pick up the {object} and place it in the basket"}]
    alphas: [2, 5, 10]         # default grid for conditions whose steers have an alpha
    record_poses: true
    conditions:
      - {name: baseline}                                   # unsteered
      - {name: prompt_fast, spec: 'prompt:"move fast, "'}  # no alpha: one cell
      - {name: fast, spec: "clamp:L25:1187,L27:188,L24:108@5", alphas: [5]}
      - {name: random, spec: "random:L25-,L27-,L24-@5#0", draws: 20}   # random seeds 0..19
      - {name: random_paired, spec: "random:L25-,L27-,L24-@5#0", draws: 10, pair_draws: true}
      - {name: told_milk, instruction: "pick up the milk and place it in the basket"}  # its own instruction

Every (task, init, seed) episode runs once per condition × alpha × draw. With `pair_draws: true` a
condition's draws are spread over the episodes instead: episode i (in task, init, seed order) runs
only draw i mod draws, so 10 draws over 10 inits cost 10 rollouts per alpha, each a different random
cluster. `control:` names the condition's matched random control (its rows' `control`, the report's "d vs
random"), or a list of controls, the matched one first: `vlalens report` then shows the condition against
each (e.g. isotropic and residual-covariance random directions: core.experiments.report.against_controls).
Rollout ids hash what defines a rollout (not its controls), so a rerun after SIGKILL, or after cells were
added to the file, skips finished rollouts. Store layout (all writes tmp + rename):
    parts/rollouts/<id>.parquet  one results row per finished rollout (the row is written last)
    features/<id>.safetensors    with `features:`, its residuals at every chunk start (core.analysis.probes)
                                 and, with `spread:`, the chunk's spread over noise draws
    parts/steps/<id>.parquet     its per-step table
    poses/<id>.parquet           body poses for replay (a side file, never compacted)
    rollouts.parquet, steps.parquet   compactions of the parts (at start and end of a sweep)
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

import numpy as np

from core.experiments.store import ResultStore, code_version  # noqa: F401  (re-exported)
from core.experiments.workers import RolloutJob

TOP_KEYS = {"name", "model", "device", "horizon", "seeds", "tasks", "alphas", "record_poses", "conditions", "features"}
TASK_KEYS = {"suite", "task", "inits", "instruction", "objects"}
COND_KEYS = {"name", "spec", "alphas", "draws", "pair_draws", "control", "instruction"}


class SweepError(ValueError):
    """A sweep file that names a bad key or value."""


def _int_list(value, where: str, lo: int = 0) -> list[int]:
    if isinstance(value, int) and not isinstance(value, bool):
        value = list(range(value)) if where.endswith("inits") else [value]
    if not isinstance(value, list) or not value or any(isinstance(v, bool) or not isinstance(v, int) or v < lo for v in value):
        raise SweepError(f"{where}: {value!r} is invalid: expected a non-empty list of ints >= {lo}")
    return value


def _alpha_list(value, where: str) -> list[float]:
    if not isinstance(value, list) or not value or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                           and np.isfinite(v) for v in value):
        raise SweepError(f"{where}: {value!r} is invalid: expected a non-empty list of finite numbers")
    return [float(v) for v in value]


def _unknown(d: dict, allowed: set, where: str) -> None:
    bad = sorted(set(d) - allowed)
    if bad:
        raise SweepError(f"{where}: unknown key {bad[0]!r} (allowed: {', '.join(sorted(allowed))})")


def control_list(value, where: str) -> list[str]:
    """A condition's `control:` as a list of condition names, the matched control first ([] for none)."""
    if value is None:
        return []
    names = [value] if isinstance(value, str) else value
    if not isinstance(names, list) or not names or not all(isinstance(v, str) and v for v in names) or \
            len(set(names)) < len(names):
        raise SweepError(f"{where}: {value!r} is invalid: expected a condition name or a list of distinct names")
    return names


def _instructions(t: dict, where: str) -> list[tuple[str | None, str | None]]:
    """A task entry's (instruction, object word) pairs: one per `objects` word, its `instruction` template's
    {object} filled (default core.sim.objects.PICK_AND_PLACE), else [(instruction or None, None)]."""
    from core.sim.objects import GROCERIES, PICK_AND_PLACE, object_word

    instr, objects = t.get("instruction"), t.get("objects")
    if instr is not None and (not isinstance(instr, str) or not instr.strip()):
        raise SweepError(f"{where}.instruction: {instr!r} is invalid: expected a non-empty string")
    if objects is None:
        if instr and "{object}" in instr:
            raise SweepError(f"{where}.instruction: {instr!r} has {{object}} but the task lists no objects: add objects: [...] to fill it")
        return [(instr, None)]
    words = [object_word(g) for g in GROCERIES]
    if not isinstance(objects, list) or not objects or len(set(map(str, objects))) < len(objects):
        raise SweepError(f"{where}.objects: {objects!r} is invalid: expected a non-empty list of distinct names "
                         f"from {', '.join(words)}")
    for o in objects:
        if not isinstance(o, str) or object_word(o.replace(" ", "_")) not in words:
            raise SweepError(f"{where}.objects: {o!r} is invalid: expected one of {', '.join(words)}")
    template = instr or PICK_AND_PLACE
    if "{object}" not in template:
        raise SweepError(f"{where}.instruction: {instr!r} is invalid with objects: expected an {{object}} to fill")
    return [(template.replace("{object}", object_word(o.replace(" ", "_"))), object_word(o.replace(" ", "_")))
            for o in objects]


def _features(value) -> tuple[tuple[int, ...], int]:
    """`features: {layers: [...], spread: N}`: the VLM layers whose residuals every rollout records at its
    chunk starts (core.analysis.probes; checked against the model when it loads), and optionally the chunk's
    spread over N extra noise draws (core.analysis.failure.ChunkSpread; 0: none)."""
    if value is None:
        return (), 0
    if not isinstance(value, dict) or "layers" not in value or set(value) - {"layers", "spread"}:
        raise SweepError(f"features: {value!r} is invalid: expected {{layers: [0, 8, ...]}} and optionally spread: N")
    layers = _int_list(value["layers"], "features.layers")
    if not layers:
        raise SweepError("features.layers: expected at least one layer")
    spread = value.get("spread", 0)
    if isinstance(spread, bool) or not isinstance(spread, int) or not (spread == 0 or 2 <= spread <= 64):
        raise SweepError(f"features.spread: {spread!r} is invalid: expected 0 (none) or a number of draws in [2, 64]")
    return tuple(sorted(set(layers))), spread


def rollout_id(**fields) -> str:
    """A stable id from what defines a rollout (key order and float formatting don't matter)."""
    blob = json.dumps(fields, sort_keys=True, default=str)
    return hashlib.sha1(blob.encode()).hexdigest()[:16]


def load_sweep(path: str | Path, model: str | None = None, device: str | None = None) -> list[RolloutJob]:
    """Parse and validate a sweep file into its jobs (deterministic order); `model`, `device`: instead of
    the file's. Raises SweepError."""
    import yaml

    from core.sim.libero import MAX_STEPS, SUITES
    from core.steering.spec import SpecError, format_spec, parse_spec

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"sweep file {str(path)!r} does not exist")
    try:
        cfg = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise SweepError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(cfg, dict):
        raise SweepError(f"{path}: expected a mapping at the top level")
    _unknown(cfg, TOP_KEYS, str(path))
    model = str(model or cfg.get("model") or "embedded")
    device = str(device or cfg.get("device") or "cpu")
    horizon = cfg.get("horizon", 300)
    if isinstance(horizon, bool) or not isinstance(horizon, int) or not 1 <= horizon <= MAX_STEPS:
        raise SweepError(f"horizon: {horizon!r} is invalid: expected an int in [1, {MAX_STEPS}]")
    seeds = _int_list(cfg.get("seeds", [0]), "seeds")
    grid = _alpha_list(cfg["alphas"], "alphas") if "alphas" in cfg else None
    record_poses = cfg.get("record_poses", True)
    if not isinstance(record_poses, bool):
        raise SweepError(f"record_poses: {record_poses!r} is invalid: expected true or false")

    features, spread = _features(cfg.get("features"))

    tasks = cfg.get("tasks")
    if not isinstance(tasks, list) or not tasks:
        raise SweepError("tasks: expected a non-empty list of {suite, task, inits}")
    episodes = []
    for i, t in enumerate(tasks):
        where = f"tasks[{i}]"
        if not isinstance(t, dict):
            raise SweepError(f"{where}: expected a mapping")
        _unknown(t, TASK_KEYS, where)
        if t.get("suite") not in SUITES:
            raise SweepError(f"{where}.suite: {t.get('suite')!r} is invalid: expected one of {', '.join(SUITES)}")
        task = _int_list(t.get("task", 0), f"{where}.task")[0]
        for init in _int_list(t.get("inits", [0]), f"{where}.inits"):
            episodes += [(t["suite"], task, init, s, instr, obj) for instr, obj in _instructions(t, where) for s in seeds]

    conds = cfg.get("conditions")
    if not isinstance(conds, list) or not conds:
        raise SweepError("conditions: expected a non-empty list of {name, spec, ...}")
    names = [c.get("name") if isinstance(c, dict) else None for c in conds]
    cells = []  # (condition, spec, alpha, draw, control, paired draws or None)
    for i, c in enumerate(conds):
        where = f"conditions[{i}]"
        if not isinstance(c, dict) or not isinstance(c.get("name"), str) or not c["name"]:
            raise SweepError(f"{where}: expected a mapping with a non-empty 'name'")
        _unknown(c, COND_KEYS, where)
        name = c["name"]
        if names.count(name) > 1:
            raise SweepError(f"{where}.name: {name!r} is used by more than one condition")
        controls = control_list(c.get("control"), f"{where}.control")
        for ctl in controls:
            if ctl not in names or ctl == name:
                raise SweepError(f"{where}.control: {ctl!r} names no other condition")
        control = controls[0] if controls else None
        instr = c.get("instruction")
        if instr is not None and (not isinstance(instr, str) or not instr.strip()):
            raise SweepError(f"{where}.instruction: {instr!r} is invalid: expected a non-empty string")
        if instr and "{object}" in instr and any(e[5] is None for e in episodes):
            raise SweepError(f"{where}.instruction: {instr!r} has {{object}}, but a task lists no objects: add objects: [...] to the tasks to fill it")
        try:
            steers = parse_spec(c.get("spec") or "none")
        except SpecError as e:
            raise SweepError(f"{where}.spec: {e}") from None
        has_alpha = any(s.alpha is not None for s in steers)
        alphas = (_alpha_list(c["alphas"], f"{where}.alphas") if "alphas" in c else grid) if has_alpha else [None]
        if has_alpha and alphas is None:  # no grid anywhere: the spec's own alpha
            alphas = [next(s.alpha for s in steers if s.alpha is not None)]
        draws = c.get("draws")
        if draws is not None:
            if not any(s.drawable for s in steers):
                raise SweepError(f"{where}.draws: only a condition with a random:… or random-vector:… steer can have draws")
            if isinstance(draws, bool) or not isinstance(draws, int) or draws < 1:
                raise SweepError(f"{where}.draws: {draws!r} is invalid: expected an int >= 1")
        paired = c.get("pair_draws", False)
        if not isinstance(paired, bool):
            raise SweepError(f"{where}.pair_draws: {paired!r} is invalid: expected true or false")
        if paired and draws is None:
            raise SweepError(f"{where}.pair_draws: needs draws: N (N <= {len(episodes)} episodes)")
        if paired and draws > len(episodes):
            raise SweepError(f"{where}.draws: {draws} is invalid with pair_draws: expected at most {len(episodes)} "
                             f"(one draw per episode = tasks x inits x seeds)")
        for alpha in alphas:
            at = [s.with_alpha(alpha) for s in steers] if alpha is not None else steers
            for d in range(draws) if draws else [None]:
                ds = [s.with_draw(d) if d is not None and s.drawable else s for s in at]
                cells.append((name, format_spec(ds), alpha, d, control, draws if paired else None, instr))

    jobs, own = [], set()
    for e, (suite, task, init, seed, task_instr, obj) in enumerate(episodes):
        for name, spec, alpha, draw, control, paired, cond_instr in cells:
            if paired is not None and draw != e % paired:
                continue
            instr = cond_instr.replace("{object}", obj or "") if cond_instr else task_instr
            rid = rollout_id(model=model, suite=suite, task=task, init=init, seed=seed, spec=spec,
                             condition=name, horizon=horizon, instruction=instr)
            if cond_instr and rid in own:  # one instruction of its own over a task's objects: one rollout
                continue
            own.add(rid)
            jobs.append(RolloutJob(rid, model, device, suite, task, init, seed, instr, spec, alpha, name, control, draw,
                            horizon, record_poses, features, spread))
    seen = set()
    for j in jobs:
        if j.rollout_id in seen:
            raise SweepError(f"condition {j.condition!r}: rollout {j.spec} (init {j.init}, seed {j.seed}) appears twice; "
                             f"remove the repeated alpha, init or seed")
        seen.add(j.rollout_id)
    return jobs


def run_sweep(path: str | Path, out: str | Path, workers: int = 1, ray_address: str | None = None,
              retry_failed: bool = False, progress: bool = True, model: str | None = None,
              device: str | None = None, conditions: list[str] | None = None) -> dict:
    """Run the sweep's missing rollouts; returns {total, skipped, done, failed, wall_s}. workers=0 runs
    in this process without Ray (debugging); otherwise one Ray actor per worker. `conditions`: only the
    rollouts of these conditions of the file (their ids are the file's, so a later run of the whole file into
    the same `out` runs only the rest)."""
    from tqdm import tqdm

    from core.experiments.workers import WORKER_THREADS, Worker, WorkersLost, run_ray

    jobs = load_sweep(path, model, device)  # validate before touching the store
    if conditions is not None:
        names = list(dict.fromkeys(j.condition for j in jobs))
        bad = [c for c in conditions if c not in names]
        if bad or not conditions:
            raise SweepError(f"--conditions: {(bad or [''])[0]!r} is not a condition of {path}: expected names "
                             f"from {', '.join(names)}")
        jobs = [j for j in jobs if j.condition in conditions]
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise ValueError(f"workers={workers!r} is invalid: expected an int >= 0")
    store = ResultStore(out)
    store.compact()
    store.root.mkdir(parents=True, exist_ok=True)
    tmp = store.root / f".sweep.yaml.{os.getpid()}.tmp"  # provenance, and the report's condition order
    tmp.write_text(Path(path).read_text())
    os.replace(tmp, store.root / "sweep.yaml")
    done = store.done_ids(include_failed=not retry_failed)
    todo = [j for j in jobs if j.rollout_id not in done]
    version = code_version()
    t0 = time.perf_counter()
    stats = dict(total=len(jobs), skipped=len(jobs) - len(todo), done=0, failed=0, resubmitted=0)
    # Rate in rollouts/min (tqdm's own would say rollout/s or s/rollout); the ETA is tqdm's.
    bar = tqdm(total=len(jobs), initial=stats["skipped"], desc="rollouts", unit="rollout", disable=not progress,
               dynamic_ncols=True, bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}{postfix}]")

    def finish(row, steps_df, poses_df, features=None):
        store.write(row, steps_df, poses_df, features)
        stats["done"] += 1
        stats["failed"] += row.get("error") is not None
        rate = 60 * stats["done"] / max(time.perf_counter() - t0, 1e-9)
        bar.set_postfix_str(f"{rate:.1f} rollouts/min, failed {stats['failed']}, resubmitted {stats['resubmitted']}",
                            refresh=False)
        bar.update(1)

    try:
        if todo and workers == 0:
            w = Worker(todo[0].model, todo[0].device, threads=WORKER_THREADS)
            for job in todo:
                finish(*w.run(job, version))
        elif todo:
            run_ray(todo, workers, ray_address, version, finish, stats)
    except WorkersLost as e:
        raise WorkersLost(f"{e}; the {stats['skipped'] + stats['done']} finished rollouts are in {store.root}: "
                          f"rerun the same command to resume") from None
    finally:  # whatever ended the run: the rows it wrote, folded in (compact is crash-safe)
        bar.close()
        store.compact()
    stats["wall_s"] = time.perf_counter() - t0
    return stats
