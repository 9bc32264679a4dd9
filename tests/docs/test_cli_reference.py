"""docs/cli.md is exactly what the argparse parser prints (regenerate with `make docs`)."""

import importlib.util

from core.paths import REPO


def _generator():
    spec = importlib.util.spec_from_file_location("cli_docs", REPO / "scripts" / "cli_docs.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_cli_reference_is_current():
    gen = _generator()
    assert gen.OUT.is_file(), "docs/cli.md is missing: run `make docs`"
    assert gen.OUT.read_text() == gen.render(), "docs/cli.md is stale: run `make docs`"


def test_reference_covers_every_command_and_flag():
    from core.cli import build_parser

    gen = _generator()
    text = gen.render()
    for path, parser in gen._commands(build_parser()):
        assert f"## {' '.join(('vlalens',) + path)}\n" in text
        for action in parser._actions:
            for flag in action.option_strings:
                assert flag in text, f"{flag} of vlalens {' '.join(path)} missing"
