"""Bad checkpoints, SAE dirs, vector files and ports: one line on stderr naming the path and what is wrong,
a non-zero exit, no traceback, nothing written."""

from __future__ import annotations

import shutil
import socket

import pytest

from core.cli import main
from modeltest_helpers import small_sae


def one_line_error(capsys, argv) -> str:
    capsys.readouterr()  # what building the fixtures printed
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc != 0 and out == ""
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    return err.strip()


def corrupt(path):
    """Truncated in the middle, as an interrupted download or copy leaves a file."""
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


@pytest.fixture
def smolvla_copy(tiny_smolvla_dir, tmp_path):
    return shutil.copytree(tiny_smolvla_dir, tmp_path / "smolvla")


@pytest.fixture
def llama_copy(tiny_llama_vla_dir, tmp_path):
    return shutil.copytree(tiny_llama_vla_dir, tmp_path / "llama")


def test_no_such_directory_and_not_a_checkpoint(capsys, tmp_path):
    out = tmp_path / "steps.parquet"
    err = one_line_error(capsys, ["rollout", "--model", "/nonexistent", "--out", str(out)])
    assert "'/nonexistent': no such directory" in err
    (tmp_path / "empty").mkdir()
    err = one_line_error(capsys, ["rollout", "--model", str(tmp_path / "empty"), "--out", str(out)])
    assert f"{tmp_path / 'empty'}: not a checkpoint" in err
    (tmp_path / "file.txt").write_text("x")
    assert "not a directory" in one_line_error(capsys, ["info", "--model", str(tmp_path / "file.txt")])
    assert not out.exists()


@pytest.mark.parametrize("kind", ["smolvla", "llama_vla"])
def test_corrupt_weights_file(capsys, request, kind, tmp_path):
    root = request.getfixturevalue("smolvla_copy" if kind == "smolvla" else "llama_copy")
    corrupt(root / "model.safetensors")
    out = tmp_path / "steps.parquet"
    err = one_line_error(capsys, ["rollout", "--model", str(root), "--out", str(out)])
    assert f"corrupt weights file {root / 'model.safetensors'}" in err and not out.exists()


def test_corrupt_config_and_processor_config(capsys, smolvla_copy):
    (smolvla_copy / "policy_preprocessor.json").write_text("")
    err = one_line_error(capsys, ["info", "--model", str(smolvla_copy)])
    assert f"corrupt processor config {smolvla_copy / 'policy_preprocessor.json'}" in err
    (smolvla_copy / "config.json").write_text('{"type": "smolvla", ')
    assert f"corrupt config {smolvla_copy / 'config.json'}" in one_line_error(capsys, ["info", "--model", str(smolvla_copy)])


@pytest.mark.parametrize("what", ["cfg.json", "sae_weights.safetensors"])
def test_corrupt_sae_dir(capsys, tiny_llama_vla_dir, tmp_path, what):
    from core.sae.saes import save_sae

    sae_dir = save_sae(small_sae(64, "vlm.L1.resid_post"), tmp_path / "sae")
    if what == "cfg.json":
        (sae_dir / what).write_text("{not json")
    else:
        corrupt(sae_dir / what)
    out = tmp_path / "pairs.pt"
    err = one_line_error(capsys, ["sae", "pairs", "--model", str(tiny_llama_vla_dir), "--layer", "1", "--sae",
                                  str(sae_dir), "--n", "2", "--out", str(out)])
    assert f"corrupt SAE {'config' if what == 'cfg.json' else 'weights file'} {sae_dir / what}" in err
    assert not out.exists()


def test_corrupt_steering_vector(capsys, tiny_llama_vla_dir, tmp_path):
    from core.sae.saes import save_sae

    sae_dir = save_sae(small_sae(64, "vlm.L1.resid_post"), tmp_path / "sae")
    vec = tmp_path / "bad.safetensors"
    vec.write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00{}garbage")
    out = tmp_path / "coact.html"
    err = one_line_error(capsys, ["sae", "coact", "--model", str(tiny_llama_vla_dir), "--n", "1", "--html", str(out),
                                  "--spec", f"sae:L1:v={vec}@4[sae={sae_dir}]"])
    assert f"corrupt steering vector file {vec}" in err and not out.exists()
    steps = tmp_path / "steps.parquet"  # a rollout checks its steers before it builds the sim
    err = one_line_error(capsys, ["rollout", "--model", str(tiny_llama_vla_dir), "--out", str(steps),
                                  "--steer", f"sae:L1:v={vec}@4[sae={sae_dir}]"])
    assert f"corrupt steering vector file {vec}" in err and not steps.exists()


def test_dashboard_port_in_use(capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        err = one_line_error(capsys, ["dashboard", "--port", str(port)])
    assert f"--port {port}: cannot serve on 127.0.0.1:{port}" in err


def test_hub_id_offline(capsys, monkeypatch):
    """An owner/name that is no local dir goes to the hub through LeRobot's loader; offline (what
    HF_HUB_OFFLINE=1 sets) that is one line too, none of huggingface_hub's retry warnings."""
    from huggingface_hub import constants

    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", True)
    out = one_line_error(capsys, ["rollout", "--model", "nobody/no-such-policy", "--steps", "2"])
    assert out == ("vlalens rollout: error: cannot download 'nobody/no-such-policy': no network (or HF_HUB_OFFLINE "
                   "is set) and not in the local hub cache (nor a local directory)")
