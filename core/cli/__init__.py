"""`vlalens`: the command line, thin over the core API. Each command group lives in its own module
exposing `register(subparsers)`; heavy imports happen inside the command functions so that
`vlalens --help` stays fast."""

from __future__ import annotations

import argparse
import importlib
import sys

# Modules under core/cli/ that register commands, in help order.
GROUPS = ["models", "analysis", "rollout", "experiments", "sae", "train", "dashboard", "reproduce", "figures", "direction", "saliency", "probe"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vlalens", description="Interpretability and steering for VLA policies.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in GROUPS:
        try:
            module = importlib.import_module(f"core.cli.{name}")
        except ModuleNotFoundError as e:
            if e.name == f"core.cli.{name}":
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return args.func(args) or 0
    except (ValueError, KeyError, IndexError, FileNotFoundError) as e:
        # Bad input: one clear line naming the bad value, no traceback.
        print(f"vlalens {args.command}: error: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:
        from core.experiments.workers import WorkersLost

        if not isinstance(e, WorkersLost):
            raise
        # A sweep's workers are gone, not its input bad: one line that says how to resume.
        print(f"vlalens {args.command}: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
