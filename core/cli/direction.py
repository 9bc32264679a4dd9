"""`vlalens direction build|scan|explain`: residual directions (core/analysis/directions.py) — build one per
layer from a contrast or from the metric's gradient, scan their open-loop effect against random directions
of the same norm, and say what one is (logit lens, aligned value vectors, SAE features)."""

from __future__ import annotations

import contextlib
import json
import sys


def _common(p, frames: int) -> None:
    p.add_argument("--model", default=None, help="hub id or checkpoint dir (default: the embedded SmolVLA-135)")
    p.add_argument("--device", default=None)
    p.add_argument("--frames", type=int, default=frames, help=f"frames to average over (default {frames})")
    p.add_argument("--dataset", nargs="*", default=None,
                   help="LeRobot dataset dir(s) (default: frames of the policy's own rollouts on the embedded task)")
    p.add_argument("--synthetic", action="store_true", help="synthetic frames (fast, off-distribution: for tests)")
    p.add_argument("--seed", type=int, default=0, help="frame draw / rollout seed")
    p.add_argument("--noise-seed", type=int, default=0, help="frame i's denoising noise seed is this + i")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")


def register(sub) -> None:
    p = sub.add_parser("direction", help="residual directions: build, scan, explain")
    ds = p.add_subparsers(dest="direction_command", metavar="SUBCOMMAND", required=True)

    b = ds.add_parser("build", help="build a direction per layer and save it (safetensors + JSON)")
    b.add_argument("--name", required=True, help="a name (saved in the user dir) or a path ending in .safetensors")
    b.add_argument("--metric", default="speed", help="speed, vertical, gripper or toward:OBJ (picks the contrast: for toward:OBJ "
                   "the instruction naming OBJ against the task's own)")
    b.add_argument("--method", choices=["caa", "grad"], default="caa",
                   help="caa: mean difference over the contrast pair; grad: mean gradient of the metric")
    b.add_argument("--contrast", nargs=2, metavar=("POS", "NEG"), default=None,
                   help="the pair (prefixes, {t} templates, or {t|OBJ}: the task's instruction naming OBJ; default: the "
                        "metric's row of the contrast table)")
    b.add_argument("--layers", default=None, help="A-B or a,b,c (default: the steerable VLM layers)")
    b.add_argument("--positions", choices=["all", "text", "image", "state"], default="all")
    _common(b, frames=12)
    b.set_defaults(func=cmd_build)

    s = ds.add_parser("scan", help="open-loop effect per layer and alpha vs the prompt and random directions")
    s.add_argument("direction", help="a direction name or .safetensors path")
    s.add_argument("--alphas", type=float, nargs="+", default=[-10.0, 10.0])
    s.add_argument("--random", type=int, default=10, help="random directions of the same norm per layer (>= 2)")
    s.add_argument("--layers", default=None, help="A-B or a,b,c (default: every layer the direction holds)")
    s.add_argument("--positions", choices=["all", "text", "image", "state"], default=None,
                   help="where to add it (default: where it was built)")
    s.add_argument("--cov", choices=["iso", "resid"], default="iso", help="the random directions' covariance")
    s.add_argument("--out", default=None, help="write the table as CSV here")
    s.add_argument("--plot", default=None, help="write the plot here (.html; otherwise plotly JSON)")
    _common(s, frames=4)
    s.set_defaults(func=cmd_scan)

    e = ds.add_parser("explain", help="logit-lens tokens, aligned value vectors and SAE features of a direction")
    e.add_argument("direction", help="a direction name or .safetensors path")
    e.add_argument("--layer", type=int, required=True)
    e.add_argument("--top", type=int, default=10)
    e.add_argument("--concept", default=None, help="also the cosine of this concept's neurons (e.g. fast)")
    e.add_argument("--sae", default="", help="SAE name or dir (default: the default SAE; 'none': skip)")
    e.add_argument("--model", default=None)
    e.add_argument("--device", default=None)
    e.add_argument("--json", action="store_true")
    e.set_defaults(func=cmd_explain)


def _frames(args, model):
    from core.analysis.attribution import log_stderr
    from core.experiments.frames import gather_frames

    if args.frames < 1:
        raise ValueError(f"--frames {args.frames}: expected an int >= 1")
    frames = gather_frames(model, args.frames, dataset=args.dataset, seed=args.seed, synthetic=args.synthetic,
                           log=log_stderr)
    source = "dataset" if args.dataset else "synthetic" if args.synthetic else "rollouts"
    return frames, dict(source=source, datasets=[str(d) for d in args.dataset or []], seed=args.seed)


def _load(args):
    from core.models import load_model

    return load_model(args.model, args.device)


def cmd_build(args) -> int:
    from core.analysis import directions as D
    from core.analysis.attribution import log_stderr, metric_fn

    metric_fn(args.metric)  # a bad metric fails before the model loads
    if args.frames < 1:
        raise ValueError(f"--frames {args.frames}: expected an int >= 1")
    with contextlib.redirect_stdout(sys.stderr):
        model = _load(args)
        frames, info = _frames(args, model)
        d = D.build_direction(model, frames, metric=args.metric, method=args.method, contrast=args.contrast,
                              layers=args.layers, positions=args.positions, noise_seed=args.noise_seed,
                              frames_info=info, log=log_stderr)
        d.name = args.name if not args.name.endswith(".safetensors") else ""
        path = D.save_direction(d, args.name)
    out = dict(path=str(path), **D.load_direction(str(path)).info())
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"saved {path} (+ {path.with_suffix('.json').name}): {d.method} direction for {d.metric}, contrast "
          f"{list(d.contrast)}, positions {d.positions}, {len(frames)} frames ({info['source']})")
    print(f"{'layer':>5} {'norm':>8}" + (f" {'cos(caa)':>9}" if d.method == "grad" else ""))
    for l in d.layers:
        extra = f" {d.meta['cos_caa'][str(l)]:>9.3f}" if d.method == "grad" else ""
        print(f"{l:>5} {d.norm(l):>8.3f}{extra}")
    return 0


def cmd_scan(args) -> int:
    from core.analysis import direction_scan as S, directions as D
    from core.analysis.attribution import log_stderr, parse_layers

    d = D.load_direction(args.direction)  # a bad name fails before the model loads
    with contextlib.redirect_stdout(sys.stderr):
        model = _load(args)
        layers = parse_layers(args.layers, model) if args.layers else None
        frames, _ = _frames(args, model)
        df = S.scan(model, d, frames, alphas=args.alphas, n_random=args.random, layers=layers,
                    positions=args.positions, cov=args.cov, noise_seed=args.noise_seed, log=log_stderr)
    best = S.best_layer(df)
    if args.out:
        df.to_csv(args.out, index=False)
    plot = str(S.plot_scan(df, args.plot)) if args.plot else None
    if args.json:
        def clean(d):  # NaN (a z or p with no spread) as null: strict JSON
            return {k: (None if isinstance(v, float) and v != v else v) for k, v in d.items()}

        rows = [clean(r) for r in df.to_dict("records")]
        print(json.dumps(dict(meta=clean(df.attrs), best_layer=best, plot=plot, rows=rows)))
        return 0
    a = df.attrs
    print(f"{d.name}: {a['metric']} of the predicted chunk over {a['n_frames']} frames, positions {a['positions']}; "
          f"plain {a['metric_plain']:.4g}, + prompt {a['metric_pos']:.4g}, - prompt {a['metric_neg']:.4g}; "
          f"{a['n_random']} random directions ({a['cov']}) of the same norm per layer")
    print(f"{'layer':>5} {'alpha':>6} {'effect':>9} {'÷prompt':>8} {'rand mean':>10} {'rand sd':>8} {'z':>7} {'p':>6}")
    for r in df.to_dict("records"):
        print(f"{r['layer']:>5} {r['alpha']:>6g} {r['effect']:>9.4f} {r['ratio']:>8.2f} {r['rand_mean']:>10.4f} "
              f"{r['rand_sd']:>8.4f} {r['z']:>7.1f} {r['p']:>6.3f}")
    pos = f"[pos={a['positions']}]" if a["positions"] != "all" else ""
    print(f"best layer: {best} (largest mean z·sign(alpha)), rank p = {a['best_p']:.3g} among the {a['n_random']} "
          f"random directions' best layers (smallest possible {1 / (a['n_random'] + 1):.3g}); "
          f"steer: dir:L{best}:v={d.name}@{max(args.alphas):g}{pos}" + (f"; plot {plot}" if plot else ""))
    return 0


def cmd_explain(args) -> int:
    from core.analysis import directions as D
    from core.analysis.direction_explain import explain

    d = D.load_direction(args.direction)
    d.vector(args.layer)  # a layer the direction lacks fails before the model loads
    if args.top < 1:
        raise ValueError(f"--top {args.top}: expected an int >= 1")
    with contextlib.redirect_stdout(sys.stderr):
        model = _load(args)
        out = explain(model, d, args.layer, k=args.top, concept=args.concept,
                        sae=None if args.sae == "none" else args.sae)
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{d.name} at {out['hook']} (norm {out['norm']:.3f}); a random direction's cosine has sd {out['cos_null_sd']:.3f}")
    for side in ("pos", "neg"):
        print(f"logit lens {side}: " + " ".join(repr(t["token"]) for t in out["logit_lens"][side]))
    print("value vectors most aligned: " + ", ".join(f"{r['neuron']} {r['cos']:+.3f}" for r in out["top_neurons"]))
    if out.get("concept"):
        c = out["concept"]
        print(f"concept {c['name']!r} neurons (signed): " + ", ".join(f"{r['neuron']} {r['cos']:+.3f}" for r in c["neurons"]))
    s = out.get("sae")
    if s:
        print(f"SAE {s['sae']} at {s['hook']} (direction layer {s['direction_layer']}), null sd {s['cos_null_sd']:.3f}: "
              + ", ".join(f"F{r['feature']} {r['cos']:+.3f}" for r in s["features"]))
    else:
        print("SAE: none reads a layer this direction holds")
    return 0
