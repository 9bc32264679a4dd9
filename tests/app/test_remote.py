"""No open door (viser has no authentication): `vlalens dashboard --host` beyond loopback is refused without
--allow-remote, and a dashboard served beyond loopback reads spec paths (sae=DIR, vector files) only under
the asset and cache dirs."""

import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from app.headless import free_port
from core.paths import is_loopback

REPO = Path(__file__).resolve().parents[2]
VLALENS = str(Path(sys.executable).with_name("vlalens"))  # the console script, as a user runs it
SAE_DIR = REPO / "assets" / "sae" / "smolvla135-L16-topk4096"


def _vlalens(*args, timeout=120):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([VLALENS, *args], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=timeout)


def test_loopback_hosts():
    assert all(is_loopback(h) for h in ("127.0.0.1", "127.3.0.1", "::1", "[::1]", "localhost", "LOCALHOST"))
    assert not any(is_loopback(h) for h in ("0.0.0.0", "", "::", "192.168.1.5", "10.0.0.1", "example.org"))


@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.5"])
def test_host_beyond_loopback_refused_without_allow_remote(host):
    t0 = time.time()
    r = _vlalens("dashboard", "--host", host, "--port", str(free_port()))
    lines = (r.stdout + r.stderr).strip().splitlines()
    assert r.returncode == 2, r.stdout + r.stderr
    assert lines == [lines[0]] and lines[0].startswith(f"vlalens dashboard: error: --host {host}: "), lines
    assert "--allow-remote" in lines[0] and "SSH tunnel" in lines[0] and "docs/sharing.md" in lines[0]
    assert "loading the model" not in r.stdout and time.time() - t0 < 60  # refused before any slow load


def test_allow_remote_warns_in_one_line_what_is_exposed():
    port = free_port()
    p = subprocess.Popen([VLALENS, "dashboard", "--host", "0.0.0.0", "--allow-remote",
                          "--port", str(port)], cwd=REPO, env={**os.environ, "OMP_NUM_THREADS": "1"},
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(p.stderr.readline, "")), daemon=True)
    reader.start()
    try:  # printed before the model loads; the dashboard itself is not needed here
        t0 = time.time()
        while not any("warning" in x for x in lines) and time.time() - t0 < 60 and p.poll() is None:
            time.sleep(0.1)
    finally:
        p.kill()
        p.wait(30)
    line = next((x for x in lines if "warning" in x), "".join(lines))
    assert line.startswith(f"[vlalens] warning: serving on 0.0.0.0:{port} with no authentication"), line
    for exposed in ("drive rollouts", "load SAE dirs", "write exports"):
        assert exposed in line, line


@pytest.fixture
def remote_dashboard(embedded_model):
    from app.server import Dashboard
    from core.paths import paths_confined

    app = Dashboard(embedded_model, host="0.0.0.0", port=free_port(), load=False, whatif=False, allow_remote=True)
    try:
        assert paths_confined()
        yield app
    finally:
        app.close()
    assert not paths_confined()


def test_dashboard_refuses_a_remote_host_without_allow_remote(embedded_model):
    from app.server import Dashboard

    with pytest.raises(ValueError, match=r"--host 0\.0\.0\.0: beyond loopback"):
        Dashboard(embedded_model, host="0.0.0.0", port=free_port(), load=False)


def test_served_remote_spec_paths_outside_assets_and_cache_refused(remote_dashboard, tmp_path):
    """The same SAE dir and vector file load from assets/, and are refused from a copy outside them."""
    from core.paths import ASSETS, cache_dir

    outside = tmp_path / "sae"
    shutil.copytree(SAE_DIR, outside)
    vector = tmp_path / "open_close.safetensors"
    shutil.copy(ASSETS / "sae" / "vectors" / "open_close.safetensors", vector)
    assert not any(outside.resolve().is_relative_to(r) for r in (ASSETS.resolve(), cache_dir().resolve()))
    c = remote_dashboard.controls
    assert c.load_spec(f"sae:L16:F3@8[sae={SAE_DIR}]")  # inside assets: applies
    good = c.current_spec()
    for spec, path in ((f"sae:L16:F3@8[sae={outside}]", outside), (f"sae:L16:v={vector}@4", vector),
                       (f"random-vector:L16:~F3@8#0[sae={outside}]", outside)):
        assert not c.load_spec(spec), spec
        msg = c.error.content
        assert str(path) in msg and "outside the dirs a remote dashboard may read" in msg, msg
        assert "Traceback" not in msg and c.current_spec() == good  # the steering unchanged
    # A relative name that walks out of assets/ is refused the same way.
    rel = os.path.relpath(outside, ASSETS / "sae")
    assert not c.load_spec(f"sae:L16:F3@8[sae={rel}]") and "outside the dirs" in c.error.content


def test_local_dashboard_reads_any_path(embedded_model, tmp_path):
    """Loopback: no confinement (a local user's own SAE dir anywhere on disk)."""
    from app.server import Dashboard
    from core.paths import paths_confined

    outside = tmp_path / "sae"
    shutil.copytree(SAE_DIR, outside)
    app = Dashboard(embedded_model, port=free_port(), load=False, whatif=False)
    try:
        assert not paths_confined()
        assert app.controls.load_spec(f"sae:L16:F3@8[sae={outside}]"), app.controls.error.content
    finally:
        app.close()
