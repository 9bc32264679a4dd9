"""`vlalens compare`, `vlalens multiplier-sweep`, `vlalens export`: the dashboard's experiments from the
command line (core.experiments.compare / .export)."""

from __future__ import annotations

import contextlib
import json
import sys

from core.cli.rollout import episode_args, episode_task


def _episode_args(p) -> None:
    episode_args(p, steps=100)
    p.add_argument("--out", default=None, help="results dir to add the rollouts to (read by report / export)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def register(sub) -> None:
    p = sub.add_parser("compare", help="baseline vs steered rollout from one seed and init; prints both and the deltas")
    p.add_argument("--steer", action="append", required=True, metavar="SPEC",
                   help="steering spec, repeatable (joined with ';'): clamp:L25:1187@5, sae:L16:v=open_close@4")
    p.add_argument("--control-draws", type=int, default=0, metavar="N",
                   help="also N rollouts of the spec's matched random control (draws 0..N-1)")
    _episode_args(p)
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("multiplier-sweep", help="one spec with its α scaled by each multiplier, plus the baseline")
    p.add_argument("--steer", action="append", required=True, metavar="SPEC")
    p.add_argument("--multipliers", default="0,0.5,1,2", help="comma-separated α multipliers (default 0,0.5,1,2)")
    _episode_args(p)
    p.set_defaults(func=cmd_multiplier_sweep)

    p = sub.add_parser("whatif", help="steered vs unsteered action chunk at one observation (same noise): no rollout")
    p.add_argument("--steer", action="append", required=True, metavar="SPEC")
    p.add_argument("--at", type=int, default=0, help="unsteered control steps run before the preview (default 0)")
    p.add_argument("--control-draws", type=int, default=0, metavar="N",
                   help="also N draws of the spec's matched random control (same layers, signs, size), one chunk each")
    episode_args(p, steps=None)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_whatif, out=None)

    p = sub.add_parser("export", help="rollouts of a results dir: parquet, manifest.json, GIF + MP4 of the policy view")
    p.add_argument("dir", help="results dir (vlalens sweep / compare --out / the dashboard's)")
    p.add_argument("--rollout", default=None, metavar="ID", help="only this rollout (and its compare pair's video)")
    p.add_argument("--out", required=True, help="folder to write the exports into")
    p.add_argument("--stride", type=int, default=2, help="render every N-th step (default 2: 10 fps video)")
    p.add_argument("--size", type=int, default=128, help="camera size in px (default 128: the embedded policy's)")
    p.set_defaults(func=cmd_export)


def _setup(args):
    """Parse the spec, load model and sim (slow loads after the cheap checks)."""
    import warnings

    warnings.filterwarnings("ignore")
    import torch

    from core.steering.spec import format_spec, parse_spec

    spec = format_spec(parse_spec(";".join(args.steer)))  # a bad spec fails before the slow loads
    suite, task, instruction = episode_task(args)
    if args.steps < 1:
        raise ValueError(f"--steps={args.steps} is invalid: expected an int >= 1")
    torch.set_num_threads(args.threads)
    from core.models import load_model
    from core.sim.libero import MAX_STEPS, policy_sim

    model = load_model(args.model, device=args.device)
    sim = policy_sim(model.info, suite, task, args.init, seed=args.seed, max_steps=min(args.steps, MAX_STEPS))
    return spec, model, sim, instruction


def _value(v) -> str:
    """A metric for the table: – where it is not a number (open_ratio is ∞ when the gripper never closed)."""
    return "–" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))


def _fmt(v) -> str:
    return "–" if v is None else (f"{v:+.4g}" if isinstance(v, float) else str(v))


def _check_control_draws(args) -> None:
    """Bad --control-draws, or a spec without a matched control, fail before any load."""
    from core.steering.spec import matched_controls

    if args.control_draws < 0:
        raise ValueError(f"--control-draws={args.control_draws} is invalid: expected an int >= 0")
    matched_controls(";".join(args.steer), args.control_draws)


def cmd_compare(args) -> int:
    from core.experiments.compare import ROLLOUT_METRICS, compare

    _check_control_draws(args)
    with contextlib.redirect_stdout(sys.stderr):  # lerobot/LIBERO print to stdout; keep it clean
        spec, model, sim, instruction = _setup(args)
        try:
            cmp = compare(model, sim, spec, init=args.init, seed=args.seed, steps=args.steps,
                          instruction=instruction, out=args.out, control_draws=args.control_draws)
        finally:
            sim.close()
    s = cmp.summary()
    if args.json:
        print(json.dumps(s))
        return 0
    print(f"compare {s['spec']} · {s['suite']} task {s['task']} init {s['init']} seed {s['seed']} · "
          f"{s['steps']} steps")
    print(f"{'metric':>12} {'baseline':>10} {'steered':>10} {'delta':>10}")
    for k in ROLLOUT_METRICS:
        b, st = (_value(s[side][k]) for side in ("baseline", "steered"))
        print(f"{k:>12} {b:>10} {st:>10} {_fmt(s['deltas'][k]):>10}")
    if s["controls"]:
        above = s["steered_above_controls"]
        print(f"matched random controls ({len(s['controls'])}; one episode: a rank, not a statistic):")
        for c in s["controls"]:
            print(f"  {c['spec']}: " + ", ".join(f"{k} {_value(c[k])}" for k in ROLLOUT_METRICS))
        print("steered above " + ", ".join(f"{k} {above[k]}/{len(s['controls'])}" for k in ROLLOUT_METRICS if above[k] is not None))
    if args.out:
        print(f"rollouts {s['baseline_id']} (baseline), {s['steered_id']} (steered) in {args.out}")
    return 0


def cmd_whatif(args) -> int:
    """The dashboard's what-if preview from the command line: both commanded eef paths and gripper."""
    import numpy as np

    from core.experiments.rollout import run_rollout
    from core.experiments.whatif import preview

    if args.at < 0:
        raise ValueError(f"--at={args.at} is invalid: expected an int >= 0")
    _check_control_draws(args)
    args.steps = max(args.at, 1)
    with contextlib.redirect_stdout(sys.stderr):
        spec, model, sim, instruction = _setup(args)
        try:
            if args.at:  # the observation an unsteered rollout reaches after --at steps
                run_rollout(model, sim, (), steps=args.at, instruction=instruction, seed=args.seed, init=args.init,
                            record_poses=False)
            else:
                sim.reset(args.init, args.seed)
            obs = sim.observation()
            if instruction:
                obs["task"] = [instruction]
            res = preview(model, obs, sim.eef_pos, spec, noise_seed=args.seed, step=args.at,
                          control_draws=args.control_draws)
        finally:
            sim.close()

    def side(actions, path):
        return {"speed": float(np.linalg.norm(actions[:, :3], axis=1).mean()), "end": path[-1].round(4).tolist(),
                "path_m": float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()),
                "gripper_mean": float(actions[:, 6].mean())}

    out = {"spec": res.spec, "init": args.init, "seed": args.seed, "at": args.at, "wall_s": res.wall_s,
           "divergence_m": res.divergence(), "base": side(res.base, res.base_path),
           "steered": side(res.steered, res.steered_path),
           "controls": [dict(spec=c, divergence_m=d, **side(a, p)) for c, d, a, p in
                        zip(res.control_specs, res.control_divergences(), res.controls, res.control_paths)]}
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"what-if {out['spec']} · init {args.init} seed {args.seed} · at step {args.at} · {res.wall_s:.2f} s")
    print(f"{'':>10} {'speed':>8} {'path m':>8} {'gripper':>8}  end point")
    for name in ("base", "steered"):
        d = out[name]
        print(f"{name:>10} {d['speed']:>8.4f} {d['path_m']:>8.4f} {d['gripper_mean']:>+8.3f}  {d['end']}")
    print(f"end points {out['divergence_m'] * 100:.1f} cm apart")
    for c in out["controls"]:
        print(f"  matched random {c['spec']}: end point {c['divergence_m'] * 100:.1f} cm from the unsteered one")
    return 0


def cmd_multiplier_sweep(args) -> int:
    from core.experiments.compare import multiplier_sweep

    try:
        mults = [float(x) for x in args.multipliers.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--multipliers={args.multipliers!r} is invalid: expected numbers like 0,0.5,1,2") from None
    with contextlib.redirect_stdout(sys.stderr):
        spec, model, sim, instruction = _setup(args)
        try:
            res = multiplier_sweep(model, sim, spec, mults, init=args.init, seed=args.seed, steps=args.steps,
                                   instruction=instruction, out=args.out)
        finally:
            sim.close()
    table = res.table()
    if args.json:
        print(json.dumps(dict(spec=res.spec, ran=res.ran, rows=table)))
        return 0
    for r in table:
        m = "baseline" if r["multiplier"] is None else f"×{r['multiplier']:g}"
        cells = " ".join(f"{k} {_fmt(v)} ({_fmt(r['deltas'][k])})" for k, v in r["metrics"].items())
        print(f"{m:>9} {r['spec']:<32} {cells}")
    return 0


def cmd_export(args) -> int:
    from core.experiments.export import export_results

    if args.size < 32:
        raise ValueError(f"--size={args.size} is invalid: expected an int >= 32")
    with contextlib.redirect_stdout(sys.stderr):
        paths = export_results(args.dir, args.out, rollout=args.rollout, stride=args.stride, image_size=args.size)
    print(json.dumps({"exported": [str(p) for p in paths]}))
    return 0
