"""`vlalens dashboard`: the viser web app (app/server.py) on a model and a LIBERO task."""

from __future__ import annotations

import sys


def default_task() -> dict:
    from core.models.embedded import embedded_task

    return {k: v for k, v in embedded_task().items() if k != "instruction"}


def register(sub) -> None:
    from core.cli.models import add_model_args

    p = sub.add_parser("dashboard", help="the interactive web dashboard (viser)")
    add_model_args(p)
    p.add_argument("--suite", default=None, help="LIBERO suite (default: the embedded task's)")
    p.add_argument("--task", type=int, default=None, help="task index in the suite")
    p.add_argument("--init", type=int, default=None, help="init state index")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--steps", type=int, default=100, help="control steps per rollout (default 100)")
    p.add_argument("--port", type=int, default=8080)
    p.add_argument("--host", default="127.0.0.1",
                   help="bind address (default 127.0.0.1); beyond loopback only with --allow-remote (docs/sharing.md)")
    p.add_argument("--allow-remote", action="store_true",
                   help="serve a --host beyond loopback: no authentication, anyone who reaches the port can drive it")
    p.add_argument("--face-budget", type=int, default=50_000, help="total mesh faces sent to the browser")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads (default 1: the faster live rate on a 2-core box, sync and async alike; "
                        "docs/benchmarks.md)")
    p.set_defaults(func=dashboard)


def dashboard(args) -> int:
    if args.face_budget < 100:
        raise ValueError(f"--face-budget {args.face_budget}: expected at least 100")
    if args.steps < 1:
        raise ValueError(f"--steps {args.steps}: expected at least 1")
    if args.threads < 1:
        raise ValueError(f"--threads {args.threads}: expected at least 1")
    from core.paths import check_host, is_loopback

    check_host(args.host, args.allow_remote)
    check_port(args.host, args.port)  # before the minute of loading: viser would quietly take the next port
    if not is_loopback(args.host):
        print(remote_warning(args.host, args.port), file=sys.stderr, flush=True)
    from app.server import serve
    from core.models import load_model

    task = default_task()
    for k in ("suite", "task", "init", "seed"):
        if getattr(args, k) is not None:
            task[k] = getattr(args, k)
    import torch

    torch.set_num_threads(args.threads)
    print("[vlalens] loading the model…", flush=True)
    model = load_model(args.model, args.device)
    serve(model, host=args.host, port=args.port, face_budget=args.face_budget, steps=args.steps,
          allow_remote=args.allow_remote, **task)
    return 0


def remote_warning(host: str, port: int) -> str:
    return (f"[vlalens] warning: serving on {host}:{port} with no authentication: anyone who reaches the port "
            f"can drive rollouts, load SAE dirs and vector files (by path, under the asset and cache dirs "
            f"only) and write exports (docs/sharing.md)")


def check_port(host: str, port: int) -> None:
    """ValueError naming the address when `port` cannot be served on `host` (in use, or not allowed)."""
    import socket

    if not 0 < port < 65536:
        raise ValueError(f"--port {port}: expected 1..65535")
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's server binds it
        try:
            s.bind((host, port))
        except OSError as e:
            raise ValueError(f"--port {port}: cannot serve on {host}:{port} ({e.strerror or e}); "
                             f"is another dashboard running? pick another port with --port") from None
