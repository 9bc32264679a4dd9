"""`vlalens rollout`, `vlalens sweep`, `vlalens report`: closed-loop runs, Ray sweeps, statistics."""

from __future__ import annotations

import contextlib
import json
import math
import sys
from pathlib import Path

def default_task() -> dict:
    from core.models.embedded import embedded_task

    d = embedded_task()
    return {"suite": d["suite"], "task": int(d["task"]), "instruction": d["instruction"]}


def episode_task(args) -> tuple[str, int, str | None]:
    """Suite, task and instruction of the episode args (the embedded task's own instruction when the episode
    is that task), after checking --threads."""
    if args.threads < 1:
        raise ValueError(f"--threads={args.threads} is invalid: expected an int >= 1")
    d = default_task()
    suite = args.suite or d["suite"]
    task = d["task"] if args.task is None else args.task
    instruction = args.instruction if args.instruction is not None else (
        d["instruction"] if (suite, task) == (d["suite"], d["task"]) else None)
    return suite, task, instruction


def episode_args(p, steps: int | None) -> None:
    """What picks one episode and how it runs: shared by rollout, compare, multiplier-sweep and whatif
    (steps=None: no --steps, the command decides how far it runs)."""
    p.add_argument("--model", default=None, help="SmolVLA hub id, or a SmolVLA, LlamaVLA or `train-embedded --out` "
                                                "checkpoint dir (default: the embedded SmolVLA-135)")
    p.add_argument("--device", default=None)
    p.add_argument("--suite", default=None, help="LIBERO suite (default from assets/embedded_task.json)")
    p.add_argument("--task", type=int, default=None)
    p.add_argument("--init", type=int, default=0, help="init state index")
    p.add_argument("--seed", type=int, default=0)
    if steps is not None:
        p.add_argument("--steps", type=int, default=steps, help="control steps per rollout (stops early on success)")
    p.add_argument("--instruction", default=None, help="override the task's instruction")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads (default 1, as sweep workers: same trajectories, and faster on a shared box)")


def register(sub) -> None:
    p = sub.add_parser("rollout", help="run one closed-loop rollout in LIBERO and print its metrics")
    p.add_argument("--steer", action="append", default=[], metavar="SPEC",
                   help='steering spec, repeatable: clamp:L25:1187@5, prompt:"move fast, ", random:5@5#3')
    episode_args(p, steps=300)
    p.add_argument("--out", default=None, help="write the per-step table to this parquet file (poses beside it)")
    p.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    p.add_argument("--async", dest="execution", action="store_const", const="async", default="sync",
                   help="compute the next chunk while the current one executes (LeRobot's asynchronous inference; "
                        "not reproducible bit for bit, labelled in the metrics)")
    p.add_argument("--past-success", dest="stop_at_success", action="store_false",
                   help="run all --steps even after the task succeeds (success stays latched; labelled in the metrics)")
    p.set_defaults(func=cmd_rollout)

    p = sub.add_parser("sweep", help="run a sweep file on Ray into a results dir (resumable)")
    p.add_argument("file", help="sweep YAML (see assets/sweeps/)")
    p.add_argument("--out", required=True, help="results dir (rerun with the same dir to resume)")
    p.add_argument("--workers", type=int, default=2, help="Ray workers (0: in-process, no Ray)")
    p.add_argument("--ray-address", default=None, help="an existing Ray cluster (default: start a local one)")
    p.add_argument("--retry-failed", action="store_true", help="rerun rollouts recorded as failed")
    p.add_argument("--model", default=None, help="run this model instead of the file's (hub id or checkpoint dir)")
    p.add_argument("--device", default=None, help="instead of the file's device")
    p.add_argument("--conditions", nargs="+", default=None, metavar="NAME",
                   help="only these conditions of the file (the same rollout ids: the whole file later runs the rest)")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("report", help="statistics of a results dir as HTML + CSV")
    p.add_argument("dir", help="results dir written by `vlalens sweep`")
    p.add_argument("--out", default=None, help="HTML file (default DIR/report.html); CSVs are written beside it")
    p.add_argument("--n-boot", type=int, default=2000, help="bootstrap resamples")
    p.add_argument("--seed", type=int, default=0, help="bootstrap seed")
    p.set_defaults(func=cmd_report)


def _clean(v):
    return None if isinstance(v, float) and not math.isfinite(v) else v  # JSON has no inf/nan


def cmd_rollout(args) -> int:
    import warnings

    warnings.filterwarnings("ignore")
    from core.experiments.rollout import SimParams, run_rollout
    from core.models import load_model
    from core.steering.spec import format_spec, parse_spec

    import torch

    steers = parse_spec(args.steer)  # bad specs fail before the slow loads
    suite, task, instruction = episode_task(args)
    torch.set_num_threads(args.threads)
    with contextlib.redirect_stdout(sys.stderr):  # lerobot/LIBERO print to stdout; keep it pure JSON
        model = load_model(args.model, device=args.device)
        r = run_rollout(model, SimParams(suite, task, args.init, args.seed), steers, steps=args.steps,
                        instruction=instruction, seed=args.seed, record_poses=bool(args.out), execution=args.execution,
                        stop_at_success=args.stop_at_success)
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        r.steps.to_parquet(out, index=False)
        if r.poses is not None:
            r.poses.to_parquet(out.with_name(out.stem + "_poses.parquet"), index=False)
    result = {"model": model.info.name, "suite": suite, "task": task, "init": args.init, "seed": args.seed,
              "instruction": r.instruction, "spec": format_spec(steers),
              "resolved": r.resolved, **{k: _clean(v) for k, v in r.metrics.items()},
              "fired": r.fired}
    if r.note:
        print(f"vlalens rollout: note: {r.note}", file=sys.stderr)
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:>12}: {v}")
    return 0


def cmd_sweep(args) -> int:
    from core.experiments.sweep import run_sweep

    with contextlib.redirect_stdout(sys.stderr):
        stats = run_sweep(args.file, args.out, workers=args.workers, ray_address=args.ray_address,
                          retry_failed=args.retry_failed, model=args.model, device=args.device,
                          conditions=args.conditions)
    print(json.dumps(stats), file=sys.stdout)
    return 0


def cmd_report(args) -> int:
    from core.experiments.report import build_report

    paths = build_report(args.dir, args.out, n_boot=args.n_boot, seed=args.seed)
    print(f"provenance: {paths['provenance']}", file=sys.stderr)
    for w in paths["warnings"]:
        print(f"vlalens report: warning: {w}", file=sys.stderr)
    print(json.dumps(paths))
    return 0
