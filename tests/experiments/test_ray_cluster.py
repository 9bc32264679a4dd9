"""A sweep on a running Ray cluster, for real: `ray start --head` on loopback plus a second node joining
it, `vlalens sweep --ray-address`, the joined node killed mid-sweep. The sweep must resubmit what that
node was running and finish with every rollout exactly once, equal to an in-process run (`--workers 0`,
same seeds, one thread). The README's "Sweeps on a Ray cluster" recipe is what this test does.

The cluster is private to the test: its own --temp-dir, unusual ports, its own auth token, and each
`ray start --block` in its own process group, which is what the test kills (never `ray stop`: that ends
every Ray process on the machine, other users' included).
"""

import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import pytest

from core.experiments.store import ResultStore
from core.experiments.sweep import load_sweep

# Marked slow (make test-all) in this small form (6 rollouts of 2 chunks): the time is the cluster's start, three
# model loads (two Ray workers, the in-process reference) and a node's death to notice, 3-5 min on 2 cores. The
# default suite keeps the all-workers-dead test below, which runs a real local Ray sweep.

SWEEP = """\
name: cluster
horizon: 16
seeds: [0]
tasks:
  - {suite: libero_object, task: 0, inits: 3}
alphas: [5]
record_poses: false
conditions:
  - {name: baseline}
  - {name: random, spec: "random:L25@5#0", draws: 1}
"""
N_JOBS = 3 * 2
RAY = str(Path(sys.executable).with_name("ray"))
METRICS = ["steps", "success", "mean_disp", "max_height", "open_ratio", "open_steps", "closed_steps", "fired",
           "instruction", "error"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ray_env(token: str) -> dict:
    # Ray >= 2.5x enables token authentication for `ray start`: every node and the driver share one token.
    # No memory monitor: on a shared test box it kills model-loading workers for other processes' memory,
    # and the death this test is about is the one it causes itself.
    return {**os.environ, "RAY_AUTH_TOKEN": token, "RAY_AUTH_MODE": "token", "OMP_NUM_THREADS": "1",
            "RAY_USAGE_STATS_ENABLED": "0", "PYTHONUNBUFFERED": "1", "RAY_memory_monitor_refresh_ms": "0"}


def _stop(proc: subprocess.Popen) -> None:
    """End one `ray start --block` and every process it spawned (its process group): TERM, then KILL."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=10)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # what TERM left behind (raylet workers) in the same group
    except ProcessLookupError:
        pass
    proc.wait()


def _sweep(file, out, *extra):
    return [sys.executable, "-m", "core", "sweep", str(file), "--out", str(out), *extra]


def _nodes(address: str, env: dict) -> dict[int, str]:
    """node manager port -> node id of the cluster's live nodes."""
    code = ("import json, ray; ray.init(address=%r, log_to_driver=False); "
            "print(json.dumps({n['NodeManagerPort']: n['NodeID'] for n in ray.nodes() if n['Alive']}))" % address)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    return {int(k): v for k, v in json.loads(out.stdout.strip().splitlines()[-1]).items()}


@pytest.fixture(scope="module")
def cluster_run(tmp_path_factory, libero_assets):
    root = tmp_path_factory.mktemp("cluster")
    file = root / "cluster.yaml"
    file.write_text(SWEEP)
    env = _ray_env(secrets.token_hex(32))
    # A short private temp dir: Ray's socket paths must stay under 107 characters.
    temp = Path(tempfile.mkdtemp(prefix="vlr-", dir="/tmp"))
    port, client_port, node_port = _free_port(), _free_port(), _free_port()
    address = f"127.0.0.1:{port}"
    common = ["--node-ip-address=127.0.0.1", "--num-cpus=1", "--disable-usage-stats", "--block"]
    procs = []
    try:
        procs.append(subprocess.Popen(
            [RAY, "start", "--head", f"--port={port}", f"--ray-client-server-port={client_port}",
             "--include-dashboard=false", f"--temp-dir={temp}", *common],
            stdout=open(root / "head.log", "w"), stderr=subprocess.STDOUT, env=env, start_new_session=True))
        deadline = time.time() + 120
        while not list(temp.glob("session_*/sockets/raylet")) and time.time() < deadline:
            assert procs[0].poll() is None, (root / "head.log").read_text()[-2000:]
            time.sleep(0.5)
        node = subprocess.Popen([RAY, "start", f"--address={address}", f"--node-manager-port={node_port}", *common],
                                stdout=open(root / "node.log", "w"), stderr=subprocess.STDOUT, env=env,
                                start_new_session=True)
        procs.append(node)
        deadline = time.time() + 120
        while node_port not in (nodes := _nodes(address, env)) and time.time() < deadline:
            assert node.poll() is None, (root / "node.log").read_text()[-2000:]
            time.sleep(1)
        assert len(nodes) == 2, nodes
        joined = nodes[node_port]

        out = root / "ray"
        log = open(root / "sweep.log", "w")
        sweep = subprocess.Popen(_sweep(file, out, "--workers", "2", "--ray-address", address),
                                 stdout=subprocess.PIPE, stderr=log, text=True, env=env)
        # Kill the joined node once it has finished a rollout: it is then running its next one.
        deadline, killed_after = time.time() + 600, None
        while time.time() < deadline and sweep.poll() is None:
            df = ResultStore(out).rollouts()
            if df is not None and df["node"].str.endswith(joined).any():
                killed_after = len(df)
                _stop(node)
                break
            time.sleep(0.2)
        stdout, _ = sweep.communicate(timeout=900)
        log.close()
        assert sweep.returncode == 0, (root / "sweep.log").read_text()[-4000:]
        assert killed_after is not None, "the joined node ran no rollout before the sweep ended"
        stats = json.loads(stdout.strip().splitlines()[-1])
    finally:
        for p in reversed(procs):
            _stop(p)
        subprocess.run(["rm", "-rf", str(temp)], check=False)

    ref = root / "inproc"
    done = subprocess.run(_sweep(file, ref, "--workers", "0"), capture_output=True, text=True,
                          env={**os.environ, "OMP_NUM_THREADS": "1"}, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    return dict(file=file, out=out, ref=ref, stats=stats, joined=joined, killed_after=killed_after,
                head=next(v for k, v in nodes.items() if k != node_port), log=(root / "sweep.log").read_text())


@pytest.mark.slow  # a two-node cluster and three model loads (3-5 min): make test-all
def test_every_rollout_once_after_node_death(cluster_run):
    r = cluster_run
    df = ResultStore(r["out"]).rollouts()
    print(f"\nkilled the joined node after {r['killed_after']} of {N_JOBS} rollouts; sweep stats {r['stats']}")
    print(df.groupby("node").size().rename("rollouts").to_string())
    assert len(df) == N_JOBS and df["rollout_id"].is_unique
    assert set(df["rollout_id"]) == {j.rollout_id for j in load_sweep(r["file"])}
    assert df["error"].isna().all(), df["error"].dropna().tolist()
    assert r["stats"]["done"] == N_JOBS and r["stats"]["failed"] == 0
    # The rollout the joined node was running when it died went to the head's worker instead.
    assert r["stats"]["resubmitted"] >= 1
    nodes = set(df["node"].str.rsplit(":", n=1).str[1])
    assert nodes == {r["head"], r["joined"]}
    assert (df["node"].str.endswith(r["joined"])).sum() <= r["killed_after"]


@pytest.mark.slow  # a two-node cluster and three model loads (3-5 min): make test-all
def test_cluster_results_equal_in_process(cluster_run):
    r = cluster_run
    a = ResultStore(r["out"]).rollouts().sort_values("rollout_id").reset_index(drop=True)
    b = ResultStore(r["ref"]).rollouts().sort_values("rollout_id").reset_index(drop=True)
    assert list(a["rollout_id"]) == list(b["rollout_id"])
    pd.testing.assert_frame_equal(a[METRICS], b[METRICS])
    sa = ResultStore(r["out"]).steps().sort_values(["rollout_id", "step"]).reset_index(drop=True)
    sb = ResultStore(r["ref"]).steps().sort_values(["rollout_id", "step"]).reset_index(drop=True)
    pd.testing.assert_frame_equal(sa, sb)
    assert (b["node"] == socket.gethostname()).all()


@pytest.mark.slow  # a two-node cluster and three model loads (3-5 min): make test-all
def test_progress_shows_rate_and_eta(cluster_run):
    last = [ln for ln in _lines(cluster_run["log"]) if "rollouts/min" in ln]
    assert last, cluster_run["log"][-2000:]
    assert f"{N_JOBS}/{N_JOBS}" in last[-1] and "<00:00" in last[-1]


def _lines(log: str) -> list[str]:
    return log.replace("\r", "\n").splitlines()


def test_every_worker_dead_ends_in_one_line_and_the_dir_resumes(tmp_path):
    """`vlalens sweep --workers 1` on its own local Ray, every worker SIGKILLed as it starts (the first and its
    MAX_ATTEMPTS replacements; found among the sweep's own descendants, by pid): the sweep ends with one line
    saying what happened, where the results are and how to resume — exit 1, no traceback — and the results dir
    holds the sweep file and no row, nothing marked failed, so a rerun runs every rollout."""
    import psutil

    from core.experiments.workers import MAX_ATTEMPTS

    file, out, log = tmp_path / "s.yaml", tmp_path / "out", tmp_path / "sweep.log"
    file.write_text(SWEEP)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "RAY_USAGE_STATS_ENABLED": "0", "RAY_memory_monitor_refresh_ms": "0"}
    with open(log, "w") as err:
        sweep = subprocess.Popen(_sweep(file, out, "--workers", "1"), stdout=subprocess.PIPE, stderr=err, text=True,
                                 env=env)
        killed, deadline = set(), time.time() + 300
        while sweep.poll() is None and time.time() < deadline:
            try:
                below = psutil.Process(sweep.pid).children(recursive=True)
            except psutil.NoSuchProcess:
                break
            for p in below:
                try:
                    if p.pid not in killed and " ".join(p.cmdline()).startswith("ray::Worker"):
                        p.kill()
                        killed.add(p.pid)
                except (psutil.NoSuchProcess, psutil.AccessDenied):
                    pass
            time.sleep(0.2)
        stdout, _ = sweep.communicate(timeout=120)
    text = log.read_text()
    assert sweep.returncode == 1 and len(killed) == 1 + MAX_ATTEMPTS, (sweep.returncode, killed, text[-3000:])
    assert "Traceback" not in text, text[-3000:]
    errors = [ln for ln in _lines(text) if "error:" in ln]
    print(f"\nkilled {len(killed)} workers; stderr's error line: {errors}")
    assert len(errors) == 1 and errors[0].startswith("vlalens sweep: error: every Ray worker died"), errors
    assert f"{N_JOBS} of {N_JOBS} rollouts not run" in errors[0] and str(out) in errors[0], errors[0]
    assert "rerun the same command to resume" in errors[0] and stdout == ""
    assert (out / "sweep.yaml").read_text() == SWEEP and not list(out.rglob("*.tmp"))
    assert ResultStore(out).done_ids() == set() and len(load_sweep(file)) == N_JOBS  # a rerun runs all 6
