"""Sweeps: a YAML file → a deterministic list of rollouts → Ray actors → an append-only parquet store.

Sweep file (every key checked; see assets/sweeps/*.yaml):
    model: embedded            # hub id or checkpoint dir otherwise
    device: cpu
    horizon: 300               # control steps per rollout (stops early on success)
    seeds: [42]                # rollout seeds
    tasks: [{suite: libero_10, task: 0, inits: 10}]   # inits: a list or N (= 0..N-1)
    alphas: [2, 5, 10]         # default grid for conditions whose steers have an alpha
    record_poses: true
    conditions:
      - {name: baseline}                                   # unsteered
      - {name: prompt_fast, spec: 'prompt:"move fast, "'}  # no alpha: one cell
      - {name: fast, spec: "clamp:L25:1187,L27:188,L24:108@5", alphas: [5]}
      - {name: random, spec: "random:L25-,L27-,L24-@5#0", draws: 20}   # random seeds 0..19
      - {name: random_paired, spec: "random:L25-,L27-,L24-@5#0", draws: 10, pair_draws: true}

Every (task, init, seed) episode runs once per condition × alpha × draw. With `pair_draws: true` a
condition's draws are spread over the episodes instead: episode i (in task, init, seed order) runs
only draw i mod draws, so 10 draws over 10 inits cost 10 rollouts per alpha, each a different random
cluster. Rollout ids hash what defines a rollout, so a rerun after SIGKILL skips finished rollouts. Store layout (all writes tmp + rename):
    parts/rollouts/<id>.parquet  one results row per finished rollout (the row is written last)
    parts/steps/<id>.parquet     its per-step table
    poses/<id>.parquet           body poses for replay (a side file, never compacted)
    rollouts.parquet, steps.parquet   compactions of the parts (at start and end of a sweep)
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.experiments.provenance import provenance
from core.experiments.store import ResultStore, code_version  # noqa: F401  (re-exported)

TOP_KEYS = {"name", "model", "device", "horizon", "seeds", "tasks", "alphas", "record_poses", "conditions"}
TASK_KEYS = {"suite", "task", "inits", "instruction"}
COND_KEYS = {"name", "spec", "alphas", "draws", "pair_draws", "control"}
class SweepError(ValueError):
    """A sweep file that names a bad key or value."""


@dataclass(frozen=True)
class Job:
    rollout_id: str
    model: str
    device: str
    suite: str
    task: int
    init: int
    seed: int
    instruction: str | None
    spec: str
    alpha: float | None
    condition: str
    control: str | None
    draw: int | None
    horizon: int
    record_poses: bool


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


def rollout_id(**fields) -> str:
    """A stable id from what defines a rollout (key order and float formatting don't matter)."""
    blob = json.dumps(fields, sort_keys=True, default=str)
    return hashlib.sha1(blob.encode()).hexdigest()[:16]


def load_sweep(path: str | Path) -> list[Job]:
    """Parse and validate a sweep file into its jobs (deterministic order). Raises SweepError."""
    import yaml

    from core.sim.libero import SUITES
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
    model = str(cfg.get("model") or "embedded")
    device = str(cfg.get("device") or "cpu")
    horizon = cfg.get("horizon", 300)
    if isinstance(horizon, bool) or not isinstance(horizon, int) or not 1 <= horizon <= 990:
        raise SweepError(f"horizon: {horizon!r} is invalid: expected an int in [1, 990]")
    seeds = _int_list(cfg.get("seeds", [0]), "seeds")
    grid = _alpha_list(cfg["alphas"], "alphas") if "alphas" in cfg else None
    record_poses = cfg.get("record_poses", True)
    if not isinstance(record_poses, bool):
        raise SweepError(f"record_poses: {record_poses!r} is invalid: expected true or false")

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
            episodes += [(t["suite"], task, init, s, t.get("instruction")) for s in seeds]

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
        control = c.get("control")
        if control is not None and control not in names:
            raise SweepError(f"{where}.control: {control!r} names no condition")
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
                raise SweepError(f"{where}.draws: only a condition with a random:… steer can have draws")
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
                cells.append((name, format_spec(ds), alpha, d, control, draws if paired else None))

    jobs = []
    for e, (suite, task, init, seed, instr) in enumerate(episodes):
        for name, spec, alpha, draw, control, paired in cells:
            if paired is not None and draw != e % paired:
                continue
            rid = rollout_id(model=model, suite=suite, task=task, init=init, seed=seed, spec=spec,
                             condition=name, horizon=horizon, instruction=instr)
            jobs.append(Job(rid, model, device, suite, task, init, seed, instr, spec, alpha, name, control, draw,
                            horizon, record_poses))
    seen = set()
    for j in jobs:
        if j.rollout_id in seen:
            raise SweepError(f"condition {j.condition!r}: rollout {j.spec} (init {j.init}, seed {j.seed}) appears twice; "
                             f"remove the repeated alpha, init or seed")
        seen.add(j.rollout_id)
    return jobs


def job_row(job: Job, version: str) -> dict:
    return dict(rollout_id=job.rollout_id, model=job.model, suite=job.suite, task=job.task, init=job.init,
                seed=job.seed, spec=job.spec, alpha=job.alpha, condition=job.condition, control=job.control,
                draw=job.draw, code_version=version,
                resolved="")  # the concrete spec that ran (random draws, concept look-ups named), set when it ran


# ----- running -------------------------------------------------------------------------------------

# One torch thread per worker: measured here (2 cores, shared), a new chunk takes 0.6 s with 1 thread and
# 4.5-14 s with 2 once other processes compete for the cores; parallelism comes from workers instead. The
# same thread count in every mode also keeps float reductions, hence trajectories, identical.
WORKER_THREADS = 1


def worker_node() -> str:
    """Where this process runs, for the results' `node` column: "hostname:<Ray node id>" inside a Ray
    worker (several nodes can share a hostname, e.g. containers or a test's loopback cluster), else the
    hostname."""
    import socket
    import sys

    ray = sys.modules.get("ray")  # never import Ray just to ask: --workers 0 runs without it
    if ray is not None and ray.is_initialized():
        return f"{socket.gethostname()}:{ray.get_runtime_context().get_node_id()}"
    return socket.gethostname()


class Worker:
    """Loads the model once and keeps one sim per task. Everything runs in one private thread: a
    LIBERO GL context only renders in the thread that created it, and Ray may call methods from others."""

    def __init__(self, model: str, device: str, threads: int = 1):
        from concurrent.futures import ThreadPoolExecutor

        self._pool = ThreadPoolExecutor(max_workers=1)
        self._sim, self._sim_key = None, None
        self._pool.submit(self._load, model, device, threads).result()

    def _load(self, model, device, threads):
        import torch

        from core.models import load_model

        torch.set_num_threads(threads)
        try:  # Ray starts actors at nice 15: on a shared box any other job would starve the sweep
            os.setpriority(os.PRIO_PROCESS, 0, min(os.getpriority(os.PRIO_PROCESS, 0), 0))
        except (PermissionError, OSError):
            pass  # an unprivileged user cannot lower niceness; the sweep then just runs slower
        self.model = load_model(None if model == "embedded" else model, device=device)
        self.node = worker_node()

    def run(self, job: Job, version: str):
        row, steps, poses = self._pool.submit(self._run, job, version).result()
        row["node"] = self.node
        return row, steps, poses

    def ready(self) -> str:
        """Returns once the model is loaded (Ray runs it after __init__): the sweep's start-up ping."""
        return self.node

    def _run(self, job: Job, version: str):
        from core.experiments.rollout import run_rollout
        from core.sim.libero import policy_sim

        row = job_row(job, version)
        t0 = time.perf_counter()
        try:
            key = (job.suite, job.task, job.horizon)
            if self._sim_key != key:  # building an env costs 5-25 s: keep it while the task stays the same
                if self._sim is not None:
                    self._sim.close()
                self._sim = None
                # max_steps = horizon: the sweep's horizon wins over LIBERO's per-suite default.
                self._sim = policy_sim(self.model.info, job.suite, job.task, job.init, seed=job.seed,
                                       max_steps=job.horizon)
                self._sim_key = key
            r = run_rollout(self.model, self._sim, job.spec, steps=job.horizon, instruction=job.instruction,
                            seed=job.seed, init=job.init, record_poses=job.record_poses, rollout_id=job.rollout_id)
        except Exception as e:  # recorded, not raised: one bad rollout must not end the sweep
            if not isinstance(e, (ValueError, IndexError, KeyError)):  # the sim may be broken: rebuild it
                self._sim_key = None
            tb = traceback.format_exc(limit=-3)
            row.update(error=f"{type(e).__name__}: {e}\n{tb}", wall_s=time.perf_counter() - t0,
                       instruction=job.instruction or "", fired="{}", **provenance(self.model, job.spec))
            return row, None, None
        m = r.metrics
        row.update({k: m[k] for k in ("steps", "success", "mean_disp", "max_height", "open_ratio", "open_steps",
                                      "closed_steps", "wall_s")},
                   instruction=r.instruction, error=None, fired=json.dumps(r.fired, sort_keys=True), **r.provenance,
                   resolved=r.resolved)
        return row, r.steps, r.poses


def run_sweep(path: str | Path, out: str | Path, workers: int = 1, ray_address: str | None = None,
              retry_failed: bool = False, progress: bool = True) -> dict:
    """Run the sweep's missing rollouts; returns {total, skipped, done, failed, wall_s}. workers=0 runs
    in this process without Ray (debugging); otherwise one Ray actor per worker."""
    from tqdm import tqdm

    jobs = load_sweep(path)  # validate before touching the store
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

    def finish(row, steps_df, poses_df):
        store.write(row, steps_df, poses_df)
        stats["done"] += 1
        stats["failed"] += row.get("error") is not None
        rate = 60 * stats["done"] / max(time.perf_counter() - t0, 1e-9)
        bar.set_postfix_str(f"{rate:.1f} rollouts/min, failed {stats['failed']}, resubmitted {stats['resubmitted']}",
                            refresh=False)
        bar.update(1)

    if todo and workers == 0:
        w = Worker(todo[0].model, todo[0].device, threads=WORKER_THREADS)
        for job in todo:
            finish(*w.run(job, version))
    elif todo:
        _run_ray(todo, workers, ray_address, version, finish, stats)
    bar.close()
    store.compact()
    stats["wall_s"] = time.perf_counter() - t0
    return stats


# A job whose worker dies this many times is recorded as failed (it may be what kills the worker, e.g. a
# segfault in the sim) instead of being resubmitted forever.
MAX_ATTEMPTS = 3
# How long the sweep waits with no worker started at all before it gives up (a worker loads its model
# in 20-40 s; on a cluster without a free CPU, or with an autoscaler still adding nodes, none may start).
START_TIMEOUT_S = 900


def _run_ray(todo: list[Job], workers: int, ray_address: str | None, version: str, finish, stats: dict) -> None:
    """One Ray actor per worker, each fed one job at a time. A job whose actor dies (its node went away,
    OOM, a segfault) goes back to the queue and runs on another actor, and a replacement actor is asked
    for; it starts wherever the cluster has a free CPU, and only then gets jobs. Results are written by
    this process only (`finish`), so every rollout lands in the store exactly once."""
    import ray
    from ray.exceptions import ObjectLostError, OutOfMemoryError, RayActorError, RayError, WorkerCrashedError

    started = not ray.is_initialized()
    if started:
        # address="local": always a private local instance, never another user's `ray start` cluster.
        kw = dict(address=ray_address) if ray_address else dict(address="local", num_cpus=workers,
                                                                 include_dashboard=False)
        ray.init(log_to_driver=False, configure_logging=False, **kw)
    # The worker is gone (its node died, Ray's memory monitor killed it, it crashed), not the rollout bad.
    lost = (RayActorError, ObjectLostError, WorkerCrashedError, OutOfMemoryError)
    threads = WORKER_THREADS
    Actor = ray.remote(num_cpus=1, max_restarts=0)(Worker)
    model, device = todo[0].model, todo[0].device
    queue = list(reversed(todo))
    attempts: dict[str, int] = {}
    pending = {}  # object ref -> (actor, job); job None: the actor's start-up ping
    idle = []  # started actors with nothing to do (kept: a job lost later can run on one at once)
    replacements = MAX_ATTEMPTS * workers

    def start_actor():
        a = Actor.remote(model, device, threads)
        pending[a.ready.remote()] = (a, None)

    def feed(actor):
        if queue:
            job = queue.pop()
            pending[actor.run.remote(job, version)] = (actor, job)
        else:
            idle.append(actor)

    def failed_row(job, error):
        row = job_row(job, version)
        row.update(error=error[:4000], fired="{}", instruction=job.instruction or "", node="")
        return row

    try:
        for _ in range(min(workers, len(todo))):
            start_actor()
        while queue or any(job is not None for _, job in pending.values()):
            if not pending:
                raise RuntimeError(f"every Ray worker died and {MAX_ATTEMPTS * workers} replacements were used up; "
                                   f"{len(queue)} rollouts not run (rerun the sweep to resume)")
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=START_TIMEOUT_S)
            if not ready:
                if all(job is None for _, job in pending.values()):
                    raise RuntimeError(f"no Ray worker started within {START_TIMEOUT_S} s: the cluster has no free "
                                       f"CPU for one (see `ray status`); rerun the sweep to resume")
                continue
            actor, job = pending.pop(ready[0])
            try:
                out = ray.get(ready[0])
            except lost as e:
                ray.kill(actor, no_restart=True)
                if job is None and getattr(e, "actor_init_failed", False):  # a bad model path, not a lost node
                    raise RuntimeError(f"a Ray worker failed to load model {model!r}: {e}") from None
                if job is not None:
                    attempts[job.rollout_id] = attempts.get(job.rollout_id, 0) + 1
                    if attempts[job.rollout_id] >= MAX_ATTEMPTS:
                        finish(failed_row(job, f"worker died {MAX_ATTEMPTS} times: {type(e).__name__}: {e}"),
                               None, None)
                    else:
                        queue.append(job)  # next out of the queue, on the next free actor
                        stats["resubmitted"] += 1
                        if idle:
                            feed(idle.pop())
                if replacements > 0 and queue:
                    replacements -= 1
                    start_actor()
                continue
            except RayError as e:  # an error in Worker.run itself (the rollout's own errors are rows)
                if job is None:
                    raise
                finish(failed_row(job, f"{type(e).__name__}: {e}"), None, None)
            else:
                if job is not None:
                    finish(*out)
            feed(actor)
    finally:
        # Idle actors, replacements still waiting for a CPU, an interrupted sweep's: free their CPUs.
        for a in idle + [a for a, _ in pending.values()]:
            ray.kill(a, no_restart=True)
        if started:
            ray.shutdown()
