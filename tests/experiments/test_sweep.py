"""A tiny real sweep (embedded model, LIBERO, Ray): SIGKILL mid-way, resume, failures recorded, provenance
of rows from a Ray worker, report built."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from core.experiments.store import ResultStore
from core.experiments.sweep import SweepError, load_sweep
from exptest_helpers import cpu_model_name, sha256

SWEEP = """\
name: tiny
horizon: 4
seeds: [0]
tasks:
  - {suite: libero_object, task: 0, inits: 1}
alphas: [5]
conditions:
  - {name: baseline}
  - {name: out_of_range, spec: "clamp:L25:99999@5"}
  - {name: random, spec: "random:L25@5#0", draws: 2}
  - {name: sae, spec: "sae:L16:v=VECTOR@4[sae=SAE]"}
"""
N_JOBS = 1 + 1 + 2 + 1


def sweep_text(own_sae_files) -> str:
    return SWEEP.replace("VECTOR", str(own_sae_files["vector"])).replace("SAE", str(own_sae_files["sae"]))


def _sweep(file, out, *extra):
    return [sys.executable, "-m", "core", "sweep", str(file), "--out", str(out), "--workers", "1", *extra]


@pytest.fixture(scope="module")
def swept(tmp_path_factory, own_sae_files, libero_assets):
    root = tmp_path_factory.mktemp("sweep")
    file, out = root / "tiny.yaml", root / "out"
    file.write_text(sweep_text(own_sae_files))
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(_sweep(file, out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    deadline = time.time() + 400
    while not list((out / "parts" / "rollouts").glob("*.parquet")) and proc.poll() is None and time.time() < deadline:
        time.sleep(0.5)
    assert proc.poll() is None, "the sweep finished before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    # What the killed run left on disk, read file by file (not through the store's de-duplicating reader).
    parts = {p.stem: pd.read_parquet(p) for p in (out / "parts" / "rollouts").glob("*.parquet")}
    done = subprocess.run(_sweep(file, out), capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return file, out, parts, done.stdout


def test_resume_after_sigkill(swept):
    file, out, parts, stdout = swept
    killed_rows = len(parts)
    assert 1 <= killed_rows < N_JOBS
    assert all(len(p) == 1 and p["rollout_id"].iloc[0] == rid for rid, p in parts.items())  # one row per part
    # The stored files after the resume, read raw: every rollout once, its steps once, and the rows the
    # killed run had finished are those very rows (same wall time), not rollouts run again.
    raw, raw_steps = pd.read_parquet(out / "rollouts.parquet"), pd.read_parquet(out / "steps.parquet")
    assert len(raw) == N_JOBS and raw["rollout_id"].is_unique
    assert not raw_steps.duplicated(["rollout_id", "step"]).any()
    kept = raw.set_index("rollout_id")
    for rid, p in parts.items():
        assert kept.loc[rid, "wall_s"] == p["wall_s"].iloc[0] and kept.loc[rid, "node"] == p["node"].iloc[0], rid
    df = ResultStore(out).rollouts()
    assert len(df) == N_JOBS and df["rollout_id"].is_unique
    assert set(df["rollout_id"]) == {j.rollout_id for j in load_sweep(file)}
    assert f'"skipped": {killed_rows}' in stdout  # finished rollouts were not redone
    steps = ResultStore(out).steps()
    ok = df[df["error"].isna()]
    assert len(steps) == 4 * len(ok) and not steps.duplicated(["rollout_id", "step"]).any()
    assert (out / "rollouts.parquet").exists() and not list((out / "parts" / "rollouts").glob("*"))
    assert len(list((out / "poses").glob("*.parquet"))) == len(ok)
    assert sorted(df["draw"].dropna().astype(int)) == [0, 1]
    # Each random draw's row names the neuron that was clamped; a concrete spec resolves to itself.
    rand = df[df["condition"] == "random"]
    assert rand["resolved"].str.fullmatch(r"clamp:L25:\d+@5").all() and rand["resolved"].nunique() == 2
    assert (df.loc[df["condition"] == "baseline", "resolved"] == "none").all()


def test_ray_worker_rows_carry_provenance(swept, own_sae_files, embedded_weights_file):
    """Rows computed in a Ray worker process: digests computed here with hashlib over the file LeRobot read
    the weights from and over this test's own SAE and vector files; the worker's one torch thread; the CPU."""
    df = ResultStore(swept[1]).rollouts().set_index("condition")
    ok = df[df["error"].isna()]
    assert ok["node"].str.fullmatch(r"[^:]+:[0-9a-f]{20,}").all(), ok["node"].tolist()  # hostname:<Ray node id>
    assert (ok["policy_sha256"] == sha256(embedded_weights_file)).all()
    assert ok.loc["sae", "sae_sha256"] == own_sae_files["sae_sha256"]
    assert ok.loc["sae", "vector_sha256"] == own_sae_files["vector_sha256"]
    assert (ok.drop(index="sae")[["sae_sha256", "vector_sha256"]] == "").all().all()
    assert (ok["torch_threads"] == "1").all() and (ok["cpu_model"] == cpu_model_name()).all()


def test_failed_rollout_recorded(swept):
    df = ResultStore(swept[1]).rollouts()
    bad = df[df["condition"] == "out_of_range"]
    assert len(bad) == 1 and bad["error"].str.contains("neuron 99999 of vlm layer 25 out of range").all()
    good = df[df["condition"] != "out_of_range"]
    assert good["error"].isna().all() and (good["steps"] == 4).all() and good["mean_disp"].gt(0).all()


def test_report_builds(swept):
    from core.experiments.report import build_report

    out = swept[1]
    paths = build_report(out, out / "rep" / "report.html", n_boot=200)
    html = Path(paths["html"]).read_text()
    assert "baseline" in html and "random α=5" in html and "out_of_range" in html
    assert "<script src=" not in html  # plotly.js inline: works offline
    summary = Path(paths["summary_csv"]).read_text()
    assert "baseline" in summary and "random" in summary and "d_spd_base" in summary
    assert Path(paths["ratio_csv"]).exists() and "out_of_range" in Path(paths["failures_csv"]).read_text()


def test_bad_sweep_file_never_touches_results(swept, tmp_path, own_sae_files):
    out = swept[1]
    before = sorted(p.stat().st_mtime_ns for p in out.rglob("*.parquet"))
    for text, msg in [(SWEEP.replace("horizon: 4", "horizn: 4"), "unknown key 'horizn'"),
                      (SWEEP.replace("libero_object", "libero_nope"), "tasks\\[0\\].suite"),
                      (SWEEP.replace("draws: 2", "draws: -2"), "draws"),
                      (SWEEP.replace('"clamp:L25:99999@5"', '"clamp:L25@5"'), "conditions\\[1\\].spec")]:
        bad = tmp_path / "bad.yaml"
        bad.write_text(text.replace("VECTOR", str(own_sae_files["vector"])).replace("SAE", str(own_sae_files["sae"])))
        with pytest.raises(SweepError, match=msg):
            load_sweep(bad)
        r = subprocess.run(_sweep(bad, out), capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and "error" in r.stderr
    assert sorted(p.stat().st_mtime_ns for p in out.rglob("*.parquet")) == before


def test_conditions_run_a_part_of_the_file_and_the_file_the_rest(tmp_path, libero_assets):
    """`--conditions`: only those conditions' rollouts, under the file's own ids, so the whole file run into the
    same dir afterwards runs only the others; a name the file lacks is refused before anything runs."""
    from core.experiments.sweep import run_sweep

    file, out = tmp_path / "two.yaml", tmp_path / "out"
    file.write_text(SWEEP.split("  - {name: random")[0])  # baseline and out_of_range: one rollout each
    with pytest.raises(SweepError, match=r"--conditions: 'blind' is not a condition of .*two.yaml: expected names "
                                         r"from baseline, out_of_range"):
        run_sweep(file, out, workers=0, progress=False, conditions=["blind"])
    assert not out.exists()
    first = run_sweep(file, out, workers=0, progress=False, conditions=["baseline"])
    assert (first["total"], first["done"]) == (1, 1)
    assert ResultStore(out).rollouts()["condition"].tolist() == ["baseline"]
    rest = run_sweep(file, out, workers=0, progress=False)
    assert (rest["total"], rest["skipped"], rest["done"]) == (2, 1, 1)
    ids = {j.condition: j.rollout_id for j in load_sweep(file)}
    assert set(ResultStore(out).rollouts()["rollout_id"]) == set(ids.values())
