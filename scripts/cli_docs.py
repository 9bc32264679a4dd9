"""Write docs/cli.md from the `vlalens` argparse parser: `make docs` (or `--check`: exit 1 when stale).

Every command's and sub-command's `--help`, as argparse prints it at a fixed width, so the reference can
be compared byte for byte with the parser (tests/docs/test_cli_reference.py).
    .venv/bin/python scripts/cli_docs.py [--check]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
OUT = ROOT / "docs" / "cli.md"
WIDTH = "100"  # argparse wraps help to $COLUMNS: fixed, so the file does not depend on the terminal

HEADER = """# CLI reference

Generated from the argparse parser by `make docs` (`scripts/cli_docs.py`): do not edit by hand.
`tests/docs/test_cli_reference.py` fails when this file and `vlalens --help` differ. Conventions the
flags share are in [getting-started.md](getting-started.md#conventions); the steering spec a `--steer`
takes is in [steering.md](steering.md).
"""


def _commands(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    """(path, parser) for the parser and every sub-command under it, in registration order."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _commands(sub, path + (name,))


def render() -> str:
    os.environ["COLUMNS"] = WIDTH
    from core.cli import build_parser

    cmds = list(_commands(build_parser()))
    index = ", ".join(f"[`{' '.join(p)}`](#{'-'.join(('vlalens',) + p)})" for p, _ in cmds if p)
    parts = [HEADER, f"Commands: {index}.\n"]
    for path, parser in cmds:
        parts.append(f"## {' '.join(('vlalens',) + path)}\n\n```text\n{parser.format_help().rstrip()}\n```\n")
    return "\n".join(parts)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if docs/cli.md differs from the parser")
    text = render()
    if ap.parse_args().check:
        if not OUT.is_file() or OUT.read_text() != text:
            print(f"{OUT.relative_to(ROOT)} is stale: run `make docs`", file=sys.stderr)
            return 1
        return 0
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(text)
    print(f"wrote {OUT.relative_to(ROOT)} ({len(text.splitlines())} lines)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
