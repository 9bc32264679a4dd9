"""`vlalens dashboard`: the viser web app (app/server.py) on a model and a LIBERO task."""

from __future__ import annotations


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
    p.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1; 0.0.0.0 exposes it)")
    p.add_argument("--face-budget", type=int, default=50_000, help="total mesh faces sent to the browser")
    p.set_defaults(func=dashboard)


def dashboard(args) -> int:
    if args.face_budget < 100:
        raise ValueError(f"--face-budget {args.face_budget}: expected at least 100")
    if args.steps < 1:
        raise ValueError(f"--steps {args.steps}: expected at least 1")
    from app.server import serve
    from core.models import load_model

    task = default_task()
    for k in ("suite", "task", "init", "seed"):
        if getattr(args, k) is not None:
            task[k] = getattr(args, k)
    print("[vlalens] loading the model…", flush=True)
    model = load_model(args.model, args.device)
    serve(model, host=args.host, port=args.port, face_budget=args.face_budget, steps=args.steps, **task)
    return 0
