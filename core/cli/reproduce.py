"""`vlalens reproduce`: rerun the README's measured tables (quick versions) and check every claim in
assets/claims.yaml against the interval measured now; exit 1 if a claim the project says it meets falls
outside (a target claims.yaml records as missed is reported, not failed)."""

from __future__ import annotations

import contextlib
import json
import sys


def register(sub) -> None:
    p = sub.add_parser("reproduce", help="rerun the README's tables and check each claimed figure against its CI")
    p.add_argument("--only", default=None, metavar="TABLE[,TABLE]",
                   help="run only these tables of assets/claims.yaml (e.g. fig3)")
    p.add_argument("--out", default="runs/reproduce", help="results dirs go to OUT/<table> (resumable)")
    p.add_argument("--workers", type=int, default=2, help="Ray workers for the sweeps")
    p.add_argument("--claims", default=None, help="claims file (default assets/claims.yaml)")
    p.add_argument("--list", action="store_true", help="list the tables and exit")
    p.add_argument("--json", default=None, metavar="FILE", help="also write every check as JSON to FILE")
    p.set_defaults(func=cmd_reproduce)


def cmd_reproduce(args) -> int:
    import time
    from dataclasses import asdict

    from core.experiments.reproduce import CLAIMS, load_claims, reproduce

    claims = args.claims or CLAIMS
    tables = load_claims(claims)
    if args.list:
        for name, t in tables.items():
            print(f"{name:<14} {len(t.get('cells') or [])} claims  {t.get('title', '')}")
        return 0
    only = [s.strip() for s in args.only.split(",") if s.strip()] if args.only else None
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(sys.stderr):  # lerobot/Ray chatter; the tables go to stdout below
        checks = reproduce(only, args.out, workers=args.workers, claims=claims,
                           log=lambda s: print(s, file=sys.__stdout__, flush=True))
    bad = [c for c in checks if c.failed]
    known = [c for c in checks if c.ok is False and c.missed]
    print(f"\n{len(checks)} cells checked, {len(bad)} outside their measured interval or target"
          f"{': ' + ', '.join(f'{c.table}/{c.cell}' for c in bad) if bad else ''}; "
          f"wall {time.perf_counter() - t0:.0f} s")
    for c in known:  # recorded as missed in claims.yaml: said plainly, not a failure
        print(f"target still missed (known): {c.table}/{c.cell}: {_g(c.measured)} against {c.how}; {c.missed}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump([asdict(c) for c in checks], f, indent=1, default=str)
    return 1 if bad else 0


def _g(x: float) -> str:
    return f"{x:.3g}" if x == x else "no value"
