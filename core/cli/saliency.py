"""`vlalens saliency`: where in the camera image an action metric comes from (gradient, occlusion and
attention maps with their deletion and insertion check; core/analysis/saliency.py)."""

from __future__ import annotations

import json


def register(sub) -> None:
    p = sub.add_parser("saliency", help="image-region saliency maps (gradient, occlusion, attention) of an action "
                       "metric, each checked by deletion and insertion against random patches")
    p.add_argument("--metric", default="speed", help="speed, vertical, gripper, toward:OBJ or action:N (one action dimension)")
    p.add_argument("--methods", default=",".join(_methods()), help="comma list of gradient, occlusion, attention")
    p.add_argument("--frames", type=int, default=32, help="frames to average over (default 32)")
    p.add_argument("--dataset", nargs="*", default=None, help="LeRobot dataset dir(s) (default: the policy's own "
                   "rollouts on the embedded task)")
    p.add_argument("--synthetic", action="store_true", help="synthetic frames instead of rollouts (fast; off-distribution)")
    p.add_argument("--camera", default=None, help="camera name (default: the model's first)")
    p.add_argument("--baseline", choices=["grey", "blur"], default="grey", help="what a removed patch becomes in the maps (the check scores with both)")
    p.add_argument("--ig-steps", type=int, default=16, help="integrated-gradients steps (default 16)")
    p.add_argument("--ks", default="1,2,4", help="check: numbers of cells deleted or inserted (default 1,2,4)")
    p.add_argument("--draws", type=int, default=8, help="check: random cell sets per k and frame (default 8)")
    p.add_argument("--png", type=int, default=4, help="frames to write overlay PNGs for (default 4)")
    p.add_argument("--seed", type=int, default=0, help="frame draw / rollout seed; random cells' seed")
    p.add_argument("--noise-seed", type=int, default=0, help="frame i's denoising noise seed is this + i")
    p.add_argument("--out", default="runs/saliency", help="output dir: maps.npz, summary.json, PNG overlays")
    p.add_argument("--model", default=None, help="hub id or checkpoint dir (default: the embedded SmolVLA-135)")
    p.add_argument("--device", default=None, help="torch device (default: cuda when available, else cpu)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=saliency)
    p = sub.add_parser("grounding", help="does the policy look at the object it is told to fetch? occlusion maps of "
                       "toward:OBJ at each episode's start against where the camera shows OBJ")
    p.add_argument("--inits", default="40:45", metavar="START:STOP", help="init states (default 40:45: no demonstration's)")
    p.add_argument("--objects", nargs="+", default=None, metavar="NAME",
                   help="scene objects to name in turn (e.g. milk_1; default: every graspable of the scene)")
    p.add_argument("--suite", default="libero_object")
    p.add_argument("--task", type=int, default=0)
    p.add_argument("--camera", default=None, help="camera name (default: the model's first)")
    p.add_argument("--out", default="runs/grounding", help="output dir: grounding.csv, summary.json")
    p.add_argument("--model", default=None, help="hub id or checkpoint dir (default: the embedded SmolVLA-135)")
    p.add_argument("--device", default=None, help="torch device (default: cuda when available, else cpu)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=grounding)


def _methods():
    from core.analysis.saliency import METHODS

    return METHODS


def _ints(text: str, flag: str, lo: int = 1) -> list[int]:
    try:
        out = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{flag} {text!r}: expected a comma list of ints >= {lo}") from None
    if not out or min(out) < lo:
        raise ValueError(f"{flag} {text!r}: expected a comma list of ints >= {lo}")
    return out


def saliency(args) -> int:
    import contextlib
    import sys
    import time
    from pathlib import Path

    import imageio.v3 as iio
    import numpy as np

    from core.analysis import attribution as A, saliency as S
    from core.cli.analysis import model_and_frames

    methods = S.check_methods(args.methods.split(","))
    metric = S.metric_of(args.metric)
    ks = _ints(args.ks, "--ks")
    for flag, v, lo in (("--frames", args.frames, 1), ("--ig-steps", args.ig_steps, 2), ("--draws", args.draws, 1),
                        ("--png", args.png, 0)):
        if v < lo:
            raise ValueError(f"{flag} {v}: expected an int >= {lo}")
    out = Path(args.out)
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(sys.stderr):
        model, frames = model_and_frames(args)
        camera = S.camera_of(model, args.camera)
        maps = []
        for i, obs in enumerate(frames):
            maps.append(S.frame_saliency(model, obs, metric, methods, camera, noise_seed=args.noise_seed + i,
                                         baseline=args.baseline, ig_steps=args.ig_steps))
            A.log_stderr(f"[saliency] frame {i + 1}/{len(frames)} ({time.perf_counter() - t0:.0f} s)")
        t_check = time.perf_counter()
        checks = S.faithfulness(model, frames, maps, metric, ks=ks, draws=args.draws, noise_seed=args.noise_seed,
                                seed=args.seed, log=A.log_stderr)
    summary = dict(metric=args.metric, methods=methods, camera=camera, n_frames=len(frames), baseline=args.baseline,
                   ig_steps=args.ig_steps, ks=ks, draws=args.draws, model=model.info.name,
                   frames_from="dataset" if args.dataset else "synthetic" if args.synthetic else "rollouts",
                   metric_mean=float(np.mean([m.metric for m in maps])),
                   ig_completeness_error=max((m.ig_delta for m in maps if m.ig_delta is not None), default=None),
                   **{t: {b: dict(own=c.own, random_curve=c.random.mean((0, 2)).tolist(),
                                  maps={m: dict(c.summary[m], top_curve=c.top[m].mean(0).tolist()) for m in methods})
                              for b, c in by_base.items()} for t, by_base in checks.items()},
                   rank_correlation=S.rank_correlations(maps),
                   check_s=round(time.perf_counter() - t_check, 1), wall_s=round(time.perf_counter() - t0, 1))
    out.mkdir(parents=True, exist_ok=True)
    curves = [c for by_base in checks.values() for c in by_base.values()]
    np.savez(out / "maps.npz", **{m: np.stack([s.maps[m] for s in maps]) for m in methods},
             metric=np.array([s.metric for s in maps]), **{f"{c.test}_{c.baseline}_random": c.random for c in curves},
             **{f"{c.test}_{c.baseline}_top_{m}": c.top[m] for c in curves for m in methods})
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    for i in range(min(args.png, len(frames))):
        img = frames[i][camera]
        for m in methods:
            iio.imwrite(out / f"frame{i}_{m}.png", S.overlay(img, maps[i].maps[m]))
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f"{args.metric} saliency on {camera} over {len(frames)} frames ({summary['frames_from']}), maps made with "
          f"the {args.baseline} baseline; the top-k cells deleted / inserted vs {args.draws} random draws, k = {ks}")
    for c in curves:
        whose = "the maps' own baseline" if c.own else "not the maps' baseline"
        print(f"{c.test} with {c.baseline} ({whose})")
        print(f"  {'map':<10} {'|Δm| top-k':>11} {'random':>8} {'excess':>9} {'95% CI':>20}  above random?")
        for m in methods:
            s = c.summary[m]
            print(f"  {m:<10} {s['top_mean']:>11.4g} {s['random_mean']:>8.4g} {s['excess']:>9.3g} "
                  f"[{s['ci'][0]:>8.3g}, {s['ci'][1]:>8.3g}]  {'yes' if s['faithful'] else 'no'}")
    for pair, rho in summary["rank_correlation"].items():
        print(f"rank correlation {pair}: {rho:.2f}")
    print(f"wrote {out}/ (maps.npz, summary.json, {min(args.png, len(frames)) * len(methods)} PNGs) in "
          f"{summary['wall_s']:.0f} s")
    return 0


def grounding(args) -> int:
    import contextlib
    import sys
    import time
    from pathlib import Path

    from core.analysis.attribution import log_stderr
    from core.cli.train import parse_inits
    from core.experiments.grounding import grounding as run, grounding_summary
    from core.models import load_model

    inits = parse_inits(args.inits)  # a bad one: one line naming it
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(sys.stderr):
        model = load_model(args.model, args.device)
        rows = run(model, inits, args.objects, args.suite, args.task, args.camera, log=log_stderr)
    summary = {**grounding_summary(rows), "model": model.info.name, "inits": f"{inits.start}:{inits.stop}",
               "wall_s": round(time.perf_counter() - t0, 1)}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows.to_csv(out / "grounding.csv", index=False)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    if args.json:
        print(json.dumps(summary))
        return 0
    s = summary
    print(f"occlusion of toward:OBJ at the first chunk, {s['n']} (init state, named object) frames "
          f"({s['out_of_view']} with the object out of view), {s['cells']} cells:")
    print(f"  top cell = the named object's  {s['top_is_named']:.2f} [{s['top_is_named_ci'][0]:.2f}, "
          f"{s['top_is_named_ci'][1]:.2f}]   chance {s['chance_top']:.3f}")
    print(f"  top cell = another object's    {s['top_is_other']:.2f} [{s['top_is_other_ci'][0]:.2f}, "
          f"{s['top_is_other_ci'][1]:.2f}]")
    print(f"  the named object's cell ranks  {s['mean_rank']:.1f} [{s['mean_rank_ci'][0]:.1f}, "
          f"{s['mean_rank_ci'][1]:.1f}] on average   chance {s['chance_rank']:.1f}")
    print(f"wrote {out}/ (grounding.csv, summary.json) in {s['wall_s']:.0f} s")
    return 0
