"""`vlalens info` and `vlalens hooks`: what a model is and where one can read or edit it."""

from __future__ import annotations

import json
from dataclasses import asdict


def add_model_args(p) -> None:
    p.add_argument("--model", default=None, help="SmolVLA hub id, or a SmolVLA or LlamaVLA checkpoint dir "
                                                "(default: the embedded SmolVLA-135)")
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
    steerable = m.info.steerable_vlm_layers
    d = asdict(m.info) | {"steerable_vlm_layers": f"{steerable.start}..{steerable.stop - 1}", "device": m.device}
    print(json.dumps(d, indent=None if args.json else 2, default=list))
    return 0


def hooks(args) -> int:
    from core.models import load_model

    print("\n".join(load_model(args.model, args.device).hook_names()))
    return 0
