"""Does the embedded policy do its task, and does it read its manner words?

Runs assets/sweeps/embedded_eval.yaml (Ray, resumable) and prints per instruction: n, success rate
with a Wilson 95 % interval, mean eef displacement per step and max eef height with bootstrap 95 %
CIs, and the quickly/slowly speed ratio and high-low height difference.

    .venv/bin/python benchmarks/eval_embedded.py [--out runs/embedded_eval] [--workers 2] [--model DIR] [--sweep FILE]

`--sweep FILE`: another sweep of the same questions; one whose conditions carry the instructions (e.g.
assets/sweeps/embedded_manner.yaml: conditions quickly/slowly/high/low over every named object) is grouped
by condition instead of by instruction.
`--model DIR` evaluates another checkpoint (e.g. a `vlalens train-embedded --out DIR`) on the same sweep;
`--plain-only` runs only the 50 plain-instruction rollouts (the success criterion).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import yaml

from core.cli.train import parse_inits
from core.experiments.stats import bootstrap_ci, wilson
from core.experiments.store import ResultStore
from core.experiments.sweep import run_sweep
from core.models.embedded import embedded_task

SWEEP = Path(__file__).resolve().parents[1] / "assets" / "sweeps" / "embedded_eval.yaml"


def training_inits(asset_dir: Path = SWEEP.parents[1] / "embedded") -> set[int]:
    """Init states the expert's demonstrations started from (its meta.json)."""
    import json

    meta_path = Path(asset_dir) / "meta.json"
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    out = set()
    for rec in meta.get("record", {}).get("recorded") or []:
        if rec and rec.get("inits"):
            out |= set(parse_inits(rec["inits"]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="runs/embedded_eval")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--model", default=None, help="checkpoint dir to evaluate instead of the embedded default")
    ap.add_argument("--plain-only", action="store_true", help="only the 50 plain-instruction rollouts")
    ap.add_argument("--sweep", default=str(SWEEP), help="the sweep file (default: assets/sweeps/embedded_eval.yaml)")
    args = ap.parse_args()
    sweep = yaml.safe_load(Path(args.sweep).read_text())
    by = "condition" if any("instruction" in c for c in sweep.get("conditions", [])) else "instruction"
    if args.model:
        sweep["model"] = str(Path(args.model).expanduser().resolve())
    if args.plain_only:
        sweep["tasks"] = [t for t in sweep["tasks"] if "instruction" not in t]
    path = Path(args.out).with_suffix(".sweep.yaml")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(sweep, sort_keys=False))
    run_sweep(path, args.out, workers=args.workers)
    df = ResultStore(args.out).rollouts()
    df = df[df["error"].isna()]
    groups = {}
    for instr, g in df.groupby(by, sort=False):
        k, n = int(g["success"].sum()), len(g)
        lo, hi = wilson(k, n)
        disp, height = g["mean_disp"].to_numpy(float), g["max_height"].to_numpy(float)
        groups[instr] = (disp, height)
        d_lo, d_hi = bootstrap_ci(np.mean, [disp])
        h_lo, h_hi = bootstrap_ci(np.mean, [height])
        print(f"{instr!r}: n={n} success {k}/{n} = {k / n:.0%} [{lo:.0%}, {hi:.0%}]  "
              f"disp {disp.mean() * 1000:.2f} mm/step [{d_lo * 1000:.2f}, {d_hi * 1000:.2f}]  "
              f"max height {height.mean():.3f} m [{h_lo:.3f}, {h_hi:.3f}]")
    seen = training_inits(args.model) if args.model else training_inits()
    if seen:
        plain = df[df["instruction"] == embedded_task()["instruction"]]
        for name, part in (("seen in training", plain[plain["init"].isin(seen)]),
                           ("unseen", plain[~plain["init"].isin(seen)])):
            k, n = int(part["success"].sum()), len(part)
            if n:
                lo, hi = wilson(k, n)
                print(f"  plain, init states {name}: {k}/{n} = {k / n:.0%} [{lo:.0%}, {hi:.0%}]")
    if args.plain_only:
        return
    quick = next(v for k, v in groups.items() if k.startswith("quickly"))
    slow = next(v for k, v in groups.items() if k.startswith("slowly"))
    high = next(v for k, v in groups.items() if k.endswith("high"))
    low = next(v for k, v in groups.items() if k.endswith("low"))  # condition names: quickly, slowly, high, low
    ratio = quick[0].mean() / slow[0].mean()
    r_lo, r_hi = bootstrap_ci(lambda a, b: a.mean() / b.mean(), [quick[0], slow[0]])
    print(f"speed ratio quickly/slowly: {ratio:.2f}x [{r_lo:.2f}, {r_hi:.2f}] (n={len(quick[0])}, {len(slow[0])})")
    diff = high[1].mean() - low[1].mean()
    d_lo, d_hi = bootstrap_ci(lambda a, b: a.mean() - b.mean(), [high[1], low[1]])
    print(f"max height high - low: {diff * 100:.1f} cm [{d_lo * 100:.1f}, {d_hi * 100:.1f}] "
          f"(n={len(high[1])}, {len(low[1])})")


if __name__ == "__main__":
    main()
