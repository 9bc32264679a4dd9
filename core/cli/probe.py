"""`vlalens probe collect|fit|direction`: what the policy knows per layer (core/analysis/probes.py) —
record residuals at every chunk start of a sweep's rollouts, fit linear probes beside their control
tasks, and save a probe's axis as a direction that `dir:` steers along."""

from __future__ import annotations

import contextlib
import json
import sys


def register(sub) -> None:
    p = sub.add_parser("probe", help="linear probes per layer on residuals recorded in rollouts")
    ps = p.add_subparsers(dest="probe_command", metavar="SUBCOMMAND", required=True)

    c = ps.add_parser("collect", help="run a sweep file with features: {layers: [...]} (resumable, Ray workers)")
    c.add_argument("file", help="sweep YAML with a features: {layers: [...]} entry (e.g. assets/sweeps/probes_quick.yaml)")
    c.add_argument("--out", required=True, help="results dir (rollouts, steps and features/<id>.safetensors)")
    c.add_argument("--workers", type=int, default=1, help="Ray workers (0: in this process)")
    c.add_argument("--model", default=None, help="instead of the file's model")
    c.add_argument("--device", default=None)
    c.add_argument("--conditions", nargs="+", default=None, metavar="NAME", help="only these conditions of the file")
    c.set_defaults(func=cmd_collect)

    f = ps.add_parser("fit", help="a probe per label, layer and position group, with its control task")
    f.add_argument("dir", help="a `probe collect` results dir")
    f.add_argument("--labels", nargs="+", default=None, help="default: all (gripper_closed grasped phase eef_z speed named success)")
    f.add_argument("--layers", type=int, nargs="+", default=None, help="default: every recorded layer")
    f.add_argument("--groups", nargs="+", default=None, choices=["text", "image", "state", "pooled"])
    f.add_argument("--folds", type=int, default=5, help="outer folds, split by rollout")
    f.add_argument("--conditions", nargs="+", default=None, help="only these sweep conditions' rollouts (default: all)")
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--out", default=None, help="write the table as CSV here (default: DIR/probes.csv)")
    f.add_argument("--plot", default=None, metavar="HTML",
                   help="also write the per-layer figure of each label (probe vs control) to this .html file")
    f.set_defaults(func=cmd_fit)

    m = ps.add_parser("failure", help="a failure meter from the features, on unseen init states, beside the progress and chunk-spread baselines")
    m.add_argument("dir", help="a `probe collect` results dir with failed and successful rollouts")
    m.add_argument("--layers", type=int, nargs="+", default=None, help="default: every recorded layer")
    m.add_argument("--group", default="pooled", choices=["text", "image", "state", "pooled"])
    m.add_argument("--eps", type=float, default=0.1, help="the false-alarm rate the threshold is calibrated for")
    m.add_argument("--folds", type=int, default=5, help="folds over init states")
    m.add_argument("--conditions", nargs="+", default=None,
                   help="only these sweep conditions' rollouts (e.g. leave out a blanked camera, which any meter sees)")
    m.add_argument("--json", action="store_true")
    m.add_argument("--save", default=None, metavar="PATH",
                   help="also fit the meter on every rollout and save it (PATH.safetensors + PATH.json) for the "
                        "dashboard's live failure-risk line")
    m.set_defaults(func=cmd_failure)

    d = ps.add_parser("direction", help="save a binary probe's axis as a direction (steer it with dir:)")
    d.add_argument("dir", help="a `probe collect` results dir")
    d.add_argument("--label", required=True, help="a two-valued label, e.g. grasped or gripper_closed")
    d.add_argument("--group", default="text", choices=["text", "image", "state", "pooled"])
    d.add_argument("--positive", default=None, help="the class it points to (default: True)")
    d.add_argument("--name", required=True, help="a direction name (user dir) or a .safetensors path")
    d.set_defaults(func=cmd_direction)


def cmd_collect(args) -> int:
    from core.experiments.sweep import load_sweep, run_sweep

    if not any(j.features for j in load_sweep(args.file, args.model, args.device)):
        raise ValueError(f"{args.file} records no features: add features: {{layers: [0, 8, ...]}} to it")
    with contextlib.redirect_stdout(sys.stderr):
        stats = run_sweep(args.file, args.out, workers=args.workers, model=args.model, device=args.device,
                          conditions=args.conditions)
    print(json.dumps(stats))
    return 0


def cmd_fit(args) -> int:
    from pathlib import Path

    from core.analysis.probes import GROUPS, fit_probes
    from core.experiments.features import probe_table

    if args.folds < 2:
        raise ValueError(f"--folds {args.folds} is invalid: expected 2 or more")
    table = probe_table(args.dir, args.conditions)
    res = fit_probes(table, args.labels, args.layers, tuple(args.groups or GROUPS), folds=args.folds, seed=args.seed,
                     log=lambda m: print(m, file=sys.stderr))
    out = Path(args.out or Path(args.dir) / "probes.csv")
    res.to_csv(out, index=False)
    if args.plot:
        from core.analysis.probes import probe_figure

        html = "".join(probe_figure(res, label).to_html(full_html=False, include_plotlyjs="cdn" if i == 0 else False)
                       for i, label in enumerate(dict.fromkeys(res["label"])))
        Path(args.plot).write_text(f"<html><body>{html}</body></html>")
    cols = ["label", "layer", "group", "score", "ci_low", "ci_high", "control", "selectivity", "majority"]
    print(res[cols].to_string(index=False, float_format=lambda x: f"{x:.3f}"))
    print(f"{len(res)} probes, {table.labels['rollout_id'].nunique()} rollouts, {len(table.labels)} chunks -> {out}",
          file=sys.stderr)
    return 0


def cmd_direction(args) -> int:
    from core.analysis.directions import save_direction
    from core.analysis.probes import LABELS, probe_direction
    from core.experiments.features import probe_table

    if args.label not in LABELS:
        raise ValueError(f"--label {args.label!r}: expected one of {', '.join(LABELS)}")
    d = probe_direction(probe_table(args.dir), args.label, args.group, positive=args.positive)
    path = save_direction(d, args.name)
    print(json.dumps({"direction": str(path), "layers": d.layers, "norms": {l: round(d.norm(l), 3) for l in d.layers}}))
    return 0


def cmd_failure(args) -> int:
    from core.analysis.failure import fit_failure
    from core.experiments.features import probe_table

    if not 0 < args.eps < 1:
        raise ValueError(f"--eps {args.eps} is invalid: expected a rate in (0, 1)")
    if args.folds < 2:
        raise ValueError(f"--folds {args.folds} is invalid: expected 2 or more")
    table = probe_table(args.dir, args.conditions)
    res = fit_failure(table, args.layers, args.group, eps=args.eps, folds=args.folds)
    out = {k: res[k] for k in ("features", "progress", "spread", "layers", "group") if k in res}
    if args.save:
        from core.analysis.failure import fit_meter, save_meter

        meter = fit_meter(table, args.layers, args.group, eps=args.eps, folds=args.folds, scores=res["scores"])
        save_meter(meter, args.save)
        out["saved"] = {"path": args.save, "tau": meter["tau"]}
        print(f"saved the meter (tau {meter['tau']:.3f}) to {args.save}.safetensors/.json", file=sys.stderr)
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    for name in ("features", "progress", "spread"):
        if name not in res:
            print("spread    (not recorded: a sweep with features: {layers: [...], spread: N} records it)")
            continue
        r = res[name]
        print(f"{name:9s} ROC-AUC {r['roc_auc']:.3f} [{r['roc_auc_ci'][0]:.3f}, {r['roc_auc_ci'][1]:.3f}]  "
              f"false alarms {r['false_alarm_rate']:.3f} (eps {r['eps']:g}, {r['n_successes']} successes)  "
              f"detected {r['detection_rate']:.3f} of {r['n_failures']} failures, median lead {r['median_lead_steps']:.0f} steps "
              f"(read up to step {r['at_step']})")
    return 0
