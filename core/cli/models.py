"""`vlalens info` and `vlalens hooks`: what a model is and where one can read or edit it."""

from __future__ import annotations

import json
from dataclasses import asdict


def add_model_args(p) -> None:
    p.add_argument("--model", default=None, help="hub id or checkpoint dir (default: the embedded SmolVLA-135)")
    p.add_argument("--device", default=None, help="torch device (default: cuda when available, else cpu)")


def register(sub) -> None:
    p = sub.add_parser("info", help="model dimensions, chunking and cameras")
    add_model_args(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=info)
    p = sub.add_parser("hooks", help="list the named hook points")
    add_model_args(p)
    p.set_defaults(func=hooks)


def info(args) -> int:
    from core.models import load_model

    m = load_model(args.model, args.device)
    d = asdict(m.info) | {"steerable_vlm_layers": f"0..{m.info.n_vlm_layers - 2}", "device": m.device}
    print(json.dumps(d, indent=None if args.json else 2, default=list))
    return 0


def hooks(args) -> int:
    from core.models import load_model

    print("\n".join(load_model(args.model, args.device).hook_names()))
    return 0
