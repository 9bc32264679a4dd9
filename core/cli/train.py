"""`vlalens train-embedded`: rebuild the embedded policy's action expert from scripted demos."""

from __future__ import annotations

import json
from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("train-embedded", help="record scripted LIBERO demos and train the embedded action expert")
    p.add_argument("--suite", default="libero_object")
    p.add_argument("--task", type=int, default=0)
    p.add_argument("--episodes", type=int, default=60, help="successful demonstrations to record")
    p.add_argument("--steps", type=int, default=2500,
                   help="optimizer steps; 0 stops after caching the prefixes (processes in parallel: see --cache-only)")
    p.add_argument("--cache-only", nargs="*", default=None, metavar="DATASET",
                   help="with --steps 0: cache only these of the --dataset list (the statistics and the vision tower "
                        "still come from all of them); none named: the vision tower only")
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--seed", type=int, default=0, help="data and training seed")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads (1 is fastest for the tiny expert and on a loaded machine)")
    p.add_argument("--work", default=None, help="dataset and logs (default: <cache>/train-embedded)")
    p.add_argument("--out", default=None, help="checkpoint dir (default: assets/embedded)")
    p.add_argument("--frame-stride", type=int, default=2,
                   help="train on frames with a fresh camera image plus every N-th frame in between")
    p.add_argument("--dataset", nargs="*", default=None,
                   help="train on these recorded datasets (from `vlalens record-demos`) instead of recording")
    p.add_argument("--attention", choices=("fused", "eager"), default="fused",
                   help="the expert's attention while training: one fused SDPA (default; 1.18x an isolated step, no "
                        "faster in the one full run) or LeRobot's eager one (the shipped checkpoint's; equal to rounding)")
    p.add_argument("--vision-steps", type=int, default=1500,
                   help="train the vision tower first for N steps on the datasets' fresh frames and their object "
                        "positions (needs datasets recorded with label.points); 0 keeps it random and frozen")
    p.add_argument("--vision-batch", type=int, default=64)
    p.add_argument("--state-proj", choices=("fixed", "trained"), default="fixed",
                   help="the state projection: a fixed random map (the older recipes) or trained through the frozen "
                        "VLM as SmolVLA trains it (the cached prefixes are the same)")
    p.add_argument("--init", default=None, metavar="DIR",
                   help="continue from this checkpoint's expert (a `train-embedded --out` dir of the same recipe: "
                        "seed, state, vision tower) with its normalisation stats; meta.json records it")
    p.set_defaults(func=run)
    p = sub.add_parser("record-demos", help="record scripted LIBERO demonstrations as a LeRobotDataset")
    p.add_argument("--suite", default="libero_object")
    p.add_argument("--task", type=int, default=0)
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--seed", type=int, default=0, help="draws the manner words")
    p.add_argument("--inits", default=None, metavar="START:STOP",
                   help="cycle through init states START..STOP-1 (default: all of the task's)")
    p.add_argument("--noise", type=float, default=0.0,
                   help="DART noise std on the executed translation in half the episodes (action units)")
    p.add_argument("--objects", nargs="+", default=None, metavar="NAME",
                   help="scene objects to fetch in turn (e.g. milk_1 butter_1, or 'all' for every graspable of the "
                        "scene); the instruction names each (default: the task's own object)")
    p.add_argument("--environment-state", action="store_true",
                   help="append the privileged object and receptacle offsets to observation.state (the older recipe)")
    p.add_argument("--cameras", nargs="+", default=["image"], metavar="KEY",
                   help="LeRobot's LIBERO cameras to record: image (the agent view, default) and image2 (the wrist); "
                        "train-embedded gives the policy the cameras its datasets hold")
    p.add_argument("--out", required=True, help="dataset root (replaced)")
    p.set_defaults(func=record_demos)


def parse_inits(text: str | None) -> range | None:
    """'START:STOP' -> range(START, STOP); the range check against the task is record()'s."""
    if text is None:
        return None
    try:
        start, stop = (int(x) for x in text.split(":"))
    except ValueError:
        raise ValueError(f"--inits {text!r} is invalid: expected START:STOP, e.g. 0:40") from None
    if stop <= start:
        raise ValueError(f"--inits {text!r} is invalid: STOP must be greater than START")
    return range(start, stop)


def record_demos(args) -> int:
    from tqdm import tqdm

    from core.training.demos import record

    if args.episodes < 1:
        raise ValueError(f"--episodes {args.episodes} must be at least 1")
    bar = tqdm(total=args.episodes, desc="scripted demos")
    _, stats = record(Path(args.out), args.suite, args.task, args.episodes, seed=args.seed,
                      inits=parse_inits(args.inits), noise=args.noise, objects=args.objects,
                      environment_state=args.environment_state, cameras=args.cameras,
                      progress=lambda st: bar.update(1))
    bar.close()
    print(json.dumps(stats))
    return 0


def run(args) -> int:
    import torch

    from core.models.embedded.build import ASSET_DIR
    from core.paths import cache_dir
    from core.training.embedded import train_embedded

    from core.training.vision import VisionRecipe

    if args.steps < 0:
        raise ValueError(f"--steps {args.steps} is invalid: expected 0 (cache the prefixes only) or more")
    for name in ("episodes", "batch", "threads", "frame_stride", "vision_batch"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} {getattr(args, name)} must be at least 1")
    if args.vision_steps < 0:
        raise ValueError(f"--vision-steps {args.vision_steps} is invalid: expected 0 (no vision training) or more")
    vision = VisionRecipe(steps=args.vision_steps, batch=args.vision_batch, seed=args.seed) if args.vision_steps else None
    torch.set_num_threads(args.threads)
    work = Path(args.work) if args.work else cache_dir() / "train-embedded"
    meta = train_embedded(work, Path(args.out) if args.out else ASSET_DIR, args.suite, args.task, args.episodes,
                          args.steps, batch=args.batch, seed=args.seed, frame_stride=args.frame_stride,
                          datasets=[Path(d) for d in args.dataset] if args.dataset else None,
                          fused=args.attention == "fused", vision=vision,
                          init=Path(args.init) if args.init else None,
                          cache_only=None if args.cache_only is None else [Path(d) for d in args.cache_only],
                          state_proj=args.state_proj)
    print(json.dumps({k: v for k, v in meta.items() if k != "stats"}, indent=1))
    return 0
