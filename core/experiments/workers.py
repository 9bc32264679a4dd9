"""Where a sweep's rollouts run: `Worker` (one model and one LIBERO env, in one private thread) and a
pool of Ray actors that survives dying workers and nodes. `core.experiments.sweep.run_sweep` feeds it jobs
and writes every result itself.
"""

from __future__ import annotations

import os
import time
import traceback

from dataclasses import dataclass

from core.experiments.provenance import provenance
from core.experiments.store import results_row


@dataclass(frozen=True)
class RolloutJob:
    """One rollout of a sweep (core.experiments.sweep.load_sweep makes them), as a worker runs it."""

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
    features: tuple[int, ...] = ()  # VLM layers whose residuals the rollout records (core.analysis.probes)
    spread: int = 0  # noise draws of the chunk-spread baseline at every chunk start (core.analysis.failure)


def job_row(job: RolloutJob, version: str, rollout=None) -> dict:
    return results_row(job.rollout_id, job.model, job.suite, job.task, job.init, job.seed, job.spec, job.alpha,
                       job.condition, job.control, job.draw, job.instruction, version, rollout)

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

    def run(self, job: RolloutJob, version: str):
        row, steps, poses, features = self._pool.submit(self._run, job, version).result()
        row["node"] = self.node
        return row, steps, poses, features

    def ready(self) -> str:
        """Returns once the model is loaded (Ray runs it after __init__): the sweep's start-up ping."""
        return self.node

    def _run(self, job: RolloutJob, version: str):
        from contextlib import nullcontext

        from core.analysis.failure import ChunkSpread
        from core.analysis.probes import FeatureRecorder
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
            spread = ChunkSpread(self.model, job.spread, seed=job.seed) if job.spread else None
            with FeatureRecorder(self.model, self._sim, job.features) if job.features else nullcontext() as rec:
                r = run_rollout(self.model, self._sim, job.spec, steps=job.horizon, instruction=job.instruction,
                                seed=job.seed, init=job.init, record_poses=job.record_poses, rollout_id=job.rollout_id,
                                on_chunk=spread)
        except Exception as e:  # recorded, not raised: one bad rollout must not end the sweep
            if not isinstance(e, (ValueError, IndexError, KeyError)):  # the sim may be broken: rebuild it
                self._sim_key = None
            tb = traceback.format_exc(limit=-3)
            row.update(error=f"{type(e).__name__}: {e}\n{tb}", wall_s=time.perf_counter() - t0,
                       instruction=job.instruction or "", fired="{}", **provenance(self.model, job.spec))
            return row, None, None, None
        features = rec.tensors() if rec is not None else None
        if features and spread is not None:
            import torch

            features["spread"] = torch.tensor([spread.spread.get(int(k), float("nan")) for k in features["step"]])
        return job_row(job, version, r), r.steps, r.poses, features




class WorkersLost(RuntimeError):
    """The sweep cannot go on: its Ray workers died, or none could start. Every finished rollout is in the
    results dir already (run_sweep writes each as it arrives), so rerunning the same command resumes."""


# A job whose worker dies this many times is recorded as failed (it may be what kills the worker, e.g. a
# segfault in the sim) instead of being resubmitted forever.
MAX_ATTEMPTS = 3
# How long the sweep waits with no worker started at all before it gives up (a worker loads its model
# in 20-40 s; on a cluster without a free CPU, or with an autoscaler still adding nodes, none may start).
START_TIMEOUT_S = 900


def run_ray(todo: list[RolloutJob], workers: int, ray_address: str | None, version: str, finish, stats: dict) -> None:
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
                raise WorkersLost(f"every Ray worker died ({min(workers, len(todo))} started, {MAX_ATTEMPTS * workers} "
                                  f"replacements used up): {len(queue)} of {len(todo)} rollouts not run")
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=START_TIMEOUT_S)
            if not ready:
                if all(job is None for _, job in pending.values()):
                    raise WorkersLost(f"no Ray worker started within {START_TIMEOUT_S} s: the cluster has no free "
                                      f"CPU for one (see `ray status`)")
                continue
            actor, job = pending.pop(ready[0])
            try:
                out = ray.get(ready[0])
            except lost as e:
                ray.kill(actor, no_restart=True)
                if job is None and getattr(e, "actor_init_failed", False):  # a bad model path, not a lost node
                    raise WorkersLost(f"a Ray worker failed to load model {model!r}: {str(e).strip().splitlines()[-1]}") from None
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
