"""Bad checkpoints, SAE dirs, vector files, specs and ports, as a user meets them: `vlalens …` in its own
process, stdout and stderr in one stream as a terminal shows them (warnings and log handlers included).
Each must print exactly one non-empty line naming the path or value and what is wrong, no traceback,
exit 2, and write nothing: neither under the results dir (the cwd, where every --out points) nor under
the cache dir (VLALENS_CACHE).

Cases that fail before any model is built run `.venv/bin/vlalens` once each. Cases that load a model first
share one process (each would otherwise pay ~10-30 s of imports): it calls the CLI's `main` once per
case with its file descriptors 1 and 2 on a fresh file, the warning filters reset, and its own cwd and
VLALENS_CACHE, after an import warm-up that must itself print nothing."""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from modeltest_helpers import small_sae

VLALENS = str(Path(sys.executable).with_name("vlalens"))


def corrupt(path: Path) -> None:
    """Truncated in the middle, as an interrupted download or copy leaves a file."""
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def wrong_shapes(path: Path) -> str:
    """Rewrites a well-formed weights file with one tensor one row short: still a valid safetensors file
    (the header check passes), the model's layout no longer fits. Returns that tensor's name."""
    from safetensors import safe_open
    from safetensors.torch import save_file

    with safe_open(str(path), framework="pt") as f:
        tensors, meta = {k: f.get_tensor(k) for k in f.keys()}, f.metadata()
    name = next(k for k, v in tensors.items() if v.dim() == 2 and v.shape[0] > 1)
    tensors[name] = tensors[name][1:].contiguous()
    save_file(tensors, str(path), metadata=meta)
    return name


def snapshot(root: Path) -> dict:
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns) if p.is_file() else None
            for p in root.rglob("*")}


class Dirs:
    """A case's results dir (its cwd) and cache dir (a file already in it), and their state before."""

    def __init__(self, root: Path):
        self.results, self.cache = root / "results", root / "cache"
        self.results.mkdir(parents=True)
        self.cache.mkdir()
        (self.cache / "kept.txt").write_text("a file already in the cache")
        self.before = snapshot(self.results), snapshot(self.cache)

    def check(self, argv: list[str], rc, output: str) -> str:
        lines = [ln for ln in output.splitlines() if ln.strip()]
        assert rc == 2, output[-3000:]
        assert len(lines) == 1 and "Traceback" not in output, output[-3000:]
        assert lines[0].startswith(f"vlalens {argv[0]}: error: "), lines[0]
        assert (snapshot(self.results), snapshot(self.cache)) == self.before, "something was written"
        return lines[0]


def one_line_error(tmp_path: Path, argv: list[str], env: dict | None = None) -> str:
    """`vlalens ARGV` in its own process; returns its one line."""
    d = Dirs(tmp_path / "run")
    proc = subprocess.run([VLALENS, *argv], cwd=d.results, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True, timeout=300, env={**os.environ, "VLALENS_CACHE": str(d.cache), **(env or {})})
    return d.check(argv, proc.returncode, proc.stdout)


# ----- no model is built: one process per case --------------------------------------------------------------

def test_no_such_directory(tmp_path):
    line = one_line_error(tmp_path, ["rollout", "--model", "/nonexistent", "--out", "steps.parquet"])
    assert line == "vlalens rollout: error: checkpoint '/nonexistent': no such directory"


def test_not_a_checkpoint(tmp_path):
    (tmp_path / "empty").mkdir()
    line = one_line_error(tmp_path, ["rollout", "--model", str(tmp_path / "empty"), "--out", "steps.parquet"])
    assert f"{tmp_path / 'empty'}: not a checkpoint (no config.json" in line


def test_not_a_directory(tmp_path):
    (tmp_path / "file.txt").write_text("x")
    assert "not a directory" in one_line_error(tmp_path, ["info", "--model", str(tmp_path / "file.txt")])


def test_hub_id_offline(tmp_path):
    """An owner/name that is no local dir goes to the hub through LeRobot's loader; offline that is one
    line too, none of huggingface_hub's retry warnings."""
    line = one_line_error(tmp_path, ["rollout", "--model", "nobody/no-such-policy", "--steps", "2"],
                          env={"HF_HUB_OFFLINE": "1"})
    assert line == ("vlalens rollout: error: cannot download 'nobody/no-such-policy': no network (or HF_HUB_OFFLINE "
                    "is set) and not in the local hub cache (nor a local directory)")


def test_corrupt_config(tiny_smolvla_dir, tmp_path):
    root = shutil.copytree(tiny_smolvla_dir, tmp_path / "smolvla")
    (root / "config.json").write_text('{"type": "smolvla", ')
    assert f"corrupt config {root / 'config.json'}" in one_line_error(tmp_path, ["info", "--model", str(root)])


def test_dashboard_port_in_use(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        line = one_line_error(tmp_path, ["dashboard", "--port", str(port)])
    assert f"--port {port}: cannot serve on 127.0.0.1:{port}" in line


def test_dashboard_bad_threads(tmp_path):
    assert one_line_error(tmp_path, ["dashboard", "--threads", "0"]) == (
        "vlalens dashboard: error: --threads 0: expected at least 1")


# ----- cases that import or load a model: one process for all -------------------------------------------------

CHILD = r"""
import json, os, sys, tempfile, traceback, warnings

def captured(fn):
    with tempfile.TemporaryFile("w+") as f:
        sys.stdout.flush(); sys.stderr.flush()
        saved = os.dup(1), os.dup(2)
        os.dup2(f.fileno(), 1); os.dup2(f.fileno(), 2)
        try:
            try:
                rc = fn()
            except SystemExit as e:
                rc = e.code
            except BaseException:
                traceback.print_exc()
                rc = 1
        finally:
            sys.stdout.flush(); sys.stderr.flush()
            os.dup2(saved[0], 1); os.dup2(saved[1], 2)
        f.seek(0)
        return rc, f.read()

def warm_up():
    import core.cli, lerobot.policies.smolvla.modeling_smolvla, sae_lens, transformers  # noqa: F401

filters, results = warnings.filters[:], {"warm-up": captured(warm_up)}
for name, case in json.loads(sys.argv[1]).items():
    os.chdir(case["cwd"])
    os.environ["VLALENS_CACHE"] = case["cache"]
    warnings.filters[:] = filters
    warnings._filters_mutated()  # a warning shown in an earlier case shows again, as in a fresh process
    from core.cli import main
    results[name] = captured(lambda: main(case["argv"]))
print(json.dumps(results))
"""


def _cases(tmp: Path, smolvla_dir: Path, llama_dir: Path) -> dict[str, tuple[list[str], str]]:
    """name -> (argv, a regex the line must match); builds each case's bad input under tmp."""
    from re import escape as lit

    from core.sae.saes import save_sae

    def copy(src, name):
        return shutil.copytree(src, tmp / name)

    def sae(name, width=64):  # 64: the tiny LlamaVLA's width
        return save_sae(small_sae(width, "vlm.L1.resid_post"), tmp / name)

    cases = {}
    for kind, src in (("smolvla", smolvla_dir), ("llama", llama_dir)):
        root = copy(src, f"corrupt-{kind}")
        corrupt(root / "model.safetensors")
        cases[f"corrupt weights, {kind}"] = (["rollout", "--model", str(root), "--out", "steps.parquet"],
                                             lit(f"corrupt weights file {root / 'model.safetensors'}"))
        root = copy(src, f"shape-{kind}")
        name = wrong_shapes(root / "model.safetensors").rsplit(".", 1)[-1]
        cases[f"wrong-shape weights, {kind}"] = (
            ["rollout", "--model", str(root), "--out", "steps.parquet"],
            lit(f"weights file {root / 'model.safetensors'} does not fit its config: size mismatch for ")
            + f".*{name}.*shape")
    root = copy(smolvla_dir, "processor")
    (root / "policy_preprocessor.json").write_text("")
    cases["corrupt processor config"] = (["info", "--model", str(root)],
                                         lit(f"corrupt processor config {root / 'policy_preprocessor.json'}"))
    for what, label in (("cfg.json", "config"), ("sae_weights.safetensors", "weights file")):
        d = sae(f"sae-{label.split()[0]}")
        if what == "cfg.json":
            (d / what).write_text("{not json")
        else:
            corrupt(d / what)
        cases[f"corrupt SAE {label}"] = (["sae", "pairs", "--model", str(llama_dir), "--layer", "1", "--sae", str(d),
                                          "--n", "2", "--out", "pairs.pt"], lit(f"corrupt SAE {label} {d / what}"))
    d = sae("sae-steer")
    corrupt(d / "sae_weights.safetensors")
    cases["corrupt SAE via rollout --steer"] = (
        ["rollout", "--model", str(llama_dir), "--out", "steps.parquet", "--steer", f"sae:L1:F1@4[sae={d}]"],
        lit(f"corrupt SAE weights file {d / 'sae_weights.safetensors'}"))
    d = sae("sae-narrow", width=32)
    cases["SAE width mismatch via rollout --steer"] = (
        ["rollout", "--model", str(llama_dir), "--out", "steps.parquet", "--steer", f"sae:L1:F1@4[sae={d}]"],
        r"\b32\b.*\b64\b|\b64\b.*\b32\b")
    vec, good = tmp / "bad.safetensors", sae("sae-ok")
    vec.write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00{}garbage")
    spec = f"sae:L1:v={vec}@4[sae={good}]"
    cases["corrupt vector, sae coact"] = (["sae", "coact", "--model", str(llama_dir), "--n", "1", "--html",
                                           "coact.html", "--spec", spec], lit(f"corrupt steering vector file {vec}"))
    cases["corrupt vector, rollout --steer"] = (["rollout", "--model", str(llama_dir), "--out", "steps.parquet",
                                                 "--steer", spec], lit(f"corrupt steering vector file {vec}"))
    cases["steer out of range"] = (["rollout", "--model", str(llama_dir), "--out", "steps.parquet", "--steer",
                                    "clamp:L99:1@5"], r"layer 99 .*0\.\.")
    return cases


CASES = ["corrupt weights, smolvla", "corrupt weights, llama", "wrong-shape weights, smolvla",
         "wrong-shape weights, llama", "corrupt processor config", "corrupt SAE config", "corrupt SAE weights file",
         "corrupt SAE via rollout --steer", "SAE width mismatch via rollout --steer", "corrupt vector, sae coact",
         "corrupt vector, rollout --steer", "steer out of range"]


@pytest.fixture(scope="module")
def loaded_cases(tmp_path_factory, tiny_smolvla_dir, tiny_llama_vla_dir):
    tmp = tmp_path_factory.mktemp("bad_input")
    (tmp / "inputs").mkdir()
    cases = _cases(tmp / "inputs", tiny_smolvla_dir, tiny_llama_vla_dir)
    assert sorted(cases) == sorted(CASES)
    dirs = {name: Dirs(tmp / f"case{i}") for i, name in enumerate(cases)}
    arg = {name: dict(argv=argv, cwd=str(dirs[name].results), cache=str(dirs[name].cache))
           for name, (argv, _) in cases.items()}
    proc = subprocess.run([sys.executable, "-c", CHILD, json.dumps(arg)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = json.loads(proc.stdout.strip().splitlines()[-1])
    assert results.pop("warm-up") == [None, ""]  # importing prints nothing
    return {name: (cases[name], dirs[name], results[name]) for name in cases}


@pytest.mark.parametrize("name", CASES)
def test_bad_input_after_a_model_import_is_one_line(loaded_cases, name):
    (argv, want), dirs, (rc, output) = loaded_cases[name]
    line = dirs.check(argv, rc, output)
    assert re.search(want, line), line
