"""Rollout runner cost and Ray sweep scaling, measured in one run.

1. One in-process rollout (embedded model, libero_object/0): env time (observation + step), policy
   time (select_action) and runner overhead (everything else: records, poses, hooks bookkeeping) per
   control step. Target: overhead <= 5 % of env + policy.
2. Steady-state sweep throughput (rollouts/min) with 1 and 2 Ray workers, after each worker has loaded
   its model and built its env (startup is printed separately: it is paid once per worker per sweep).
   Target: speed-up >= 1.7x. Worker torch threads as `vlalens sweep` sets them (1).

    .venv/bin/python benchmarks/bench_rollout.py [--steps 48] [--rollouts 6]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
warnings.filterwarnings("ignore")


def bench_runner(steps: int) -> None:
    from core.experiments.rollout import run_rollout
    from core.models import load_model
    from core.sim.libero import policy_sim

    import torch

    from core.experiments.workers import WORKER_THREADS

    torch.set_num_threads(WORKER_THREADS)  # as a sweep worker runs it (and fastest on a shared machine)
    model = load_model(None, device="cpu")
    sim = policy_sim(model.info, "libero_object", 0, 0, seed=0)
    run_rollout(model, sim, None, steps=2, seed=0)  # warm-up: first-call costs are not per-step costs
    r = run_rollout(model, sim, "clamp:L25:1187@5", steps=steps, seed=0, record_poses=True)
    t = r.timing
    n = t["steps"]
    over = t["total_s"] - t["env_s"] - t["policy_s"]
    print(f"[runner] {n} steps, {int(r.steps['chunk_start'].sum())} chunks, poses + hooks recorded")
    print(f"[runner] per control step: env {1e3 * t['env_s'] / n:.1f} ms, policy {1e3 * t['policy_s'] / n:.1f} ms, "
          f"runner overhead {1e3 * over / n:.2f} ms = {100 * over / (t['env_s'] + t['policy_s']):.2f} % "
          f"of env + policy (target <= 5 %)")
    sim.close()


def bench_sweep(workers: int, jobs, version: str, threads: int | None = None) -> tuple[float, float]:
    """(startup s, steady-state rollouts/min) for `workers` Ray actors."""
    import ray

    from core.experiments.workers import WORKER_THREADS, Worker

    ray.init(address="local", num_cpus=workers, include_dashboard=False, log_to_driver=False)
    try:
        threads = threads or WORKER_THREADS
        Actor = ray.remote(num_cpus=1)(Worker)
        t0 = time.perf_counter()
        actors = [Actor.remote("embedded", "cpu", threads) for _ in range(workers)]
        ray.get([a.run.remote(jobs[0], version) for a in actors])  # model loaded, env built, warm
        startup = time.perf_counter() - t0
        queue = list(jobs)
        t1 = time.perf_counter()
        running = {a.run.remote(queue.pop(), version): a for a in actors}
        done = 0
        while running:
            ready, _ = ray.wait(list(running))
            a = running.pop(ready[0])
            row = ray.get(ready[0])[0]
            assert row["error"] is None, row["error"]
            done += 1
            if queue:
                running[a.run.remote(queue.pop(), version)] = a
        return startup, 60 * done / (time.perf_counter() - t1)
    finally:
        ray.shutdown()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=48, help="control steps of the runner benchmark")
    ap.add_argument("--rollouts", type=int, default=6, help="rollouts per throughput measurement")
    ap.add_argument("--horizon", type=int, default=32, help="steps per throughput rollout")
    ap.add_argument("--threads", type=int, default=None, help="torch threads per worker (default: the sweep's, 1)")
    args = ap.parse_args()
    print(f"[machine] {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    bench_runner(args.steps)

    from core.experiments.sweep import code_version, load_sweep

    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "bench.yaml"
        f.write_text(f"horizon: {args.horizon}\nseeds: [0]\nrecord_poses: true\n"
                     f"tasks: [{{suite: libero_object, task: 0, inits: {args.rollouts}}}]\n"
                     "conditions: [{name: baseline}]\n")
        jobs = load_sweep(f)
    version = code_version()
    res = {}
    for w in (1, 2):
        startup, rpm = bench_sweep(w, jobs, version, args.threads)
        res[w] = rpm
        print(f"[sweep] {w} worker(s): startup {startup:.0f} s, {rpm:.2f} rollouts/min "
              f"({args.rollouts} x {args.horizon} steps), load average {os.getloadavg()[0]:.1f}")
    print(f"[sweep] speed-up 2 vs 1 workers: {res[2] / res[1]:.2f}x (target >= 1.7x; on a shared, oversubscribed "
          f"machine two processes also get two shares of the CPU, so read it against the load average)")


if __name__ == "__main__":
    main()
