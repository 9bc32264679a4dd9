"""`vlalens figures`: the docs' plots as static PNG files, from results dirs, density/attribution JSON, or
(with no source) the measured intervals in assets/claims.yaml and docs/results/data/."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("figures", help="write the docs' plots as PNG files (from results dirs, JSON or the claims)")
    p.add_argument("sources", nargs="*", metavar="SOURCE",
                   help="results dirs (vlalens sweep / reproduce), `vlalens density --json` or `vlalens attribute "
                        "--out` files, a compare folder of `vlalens export` (its side-by-side GIF, made small) "
                        "(default: assets/claims.yaml's sweep tables, docs/results/data/*.json and the screenshot)")
    p.add_argument("--out", default="docs/img", help="directory for the PNG files (default docs/img)")
    p.add_argument("--data", default=None, metavar="DIR",
                   help="also write the compact data each JSON source's figure is drawn from (docs/results/data)")
    p.add_argument("--claims", default=None, help="claims file (default assets/claims.yaml)")
    p.set_defaults(func=cmd_figures)


def cmd_figures(args) -> int:
    from core.experiments.figures import build_figures

    paths = build_figures(args.sources, out=args.out, data_out=args.data, claims=args.claims)
    for p in paths:
        print(f"{p}  {p.stat().st_size / 1024:.0f} kB")
    if not paths:
        print("nothing to draw: no source has a figure's data")
    return 0
