"""The direction tab on a real viser server (no browser), and the live rollout running a `target:` controller:
the worker feeds it the measured speed at every chunk boundary, so its α moves while the rollout runs."""

import threading

import pytest
import torch

from app.headless import free_port


@pytest.fixture(scope="module")
def tiny_dir(tiny_model, tmp_path_factory):
    from core.analysis.directions import Direction, save_direction

    g = torch.Generator().manual_seed(0)
    d = Direction({l: torch.randn(tiny_model.info.d_model, generator=g) for l in tiny_model.info.steerable_vlm_layers})
    return str(save_direction(d, tmp_path_factory.mktemp("dir") / "tiny.safetensors"))


def test_panel_spec_explain_and_add(tiny_model, tiny_dir):
    import viser

    from app.panels.direction import DirectionPanel, direction_spec
    from core.steering.spec import format_spec, parse_spec

    for s in (direction_spec("fast_slow", 2, "text", 5.0), direction_spec("fast_slow", 2, "all", -2.5, 1.3, 6.36),
              direction_spec("fast_slow", 2, "text", -5, 0.85, 0)):
        assert format_spec(parse_spec(s)) == s
    assert direction_spec("fast_slow", 2, "all", -2.5, 1.3, 6.36) == "target:1.3(dir:L2:v=fast_slow@-2.5)[ref=6.36]"
    # ref 0: the twin reference (each chunk against its unsteered twin), no ref= in the spec
    assert direction_spec("fast_slow", 2, "text", -5, 0.85, 0) == "target:0.85(dir:L2:v=fast_slow@-5[pos=text])"
    server = viser.ViserServer(port=free_port(), verbose=False)
    try:
        added = []
        panel = DirectionPanel(server.gui, tiny_model, on_add=added.append)
        panel.name.options = [tiny_dir]
        panel.name.value, panel.layer.value, panel.target.value = tiny_dir, 1, 1.5
        panel.add_steer()
        assert added == [f"target:1.5(dir:L1:v={tiny_dir}@5[pos=text])[ref=5.2]"]
        panel.explain()
        assert "logit lens +" in panel.out.content and "value vectors along it" in panel.out.content
    finally:
        server.stop()


def test_live_rollout_runs_the_controller(tiny_model, tiny_dir, libero_assets):
    from app.worker import RolloutWorker

    w = RolloutWorker(tiny_model)
    loaded = threading.Event()
    w.load(done=lambda sim, err: loaded.set(), suite="libero_object", task=0, init=0, seed=0, image_size=64)
    assert loaded.wait(180)
    try:
        spec = f"target:3(dir:L1:v={tiny_dir}@0)[ref=50,max=8]"  # far above what the arm does: α climbs
        alphas, done, out = [], threading.Event(), {}

        def on_step(rec, poses, frame, live):
            alphas.append(live.controllers[0].alpha_now)

        def finish(result, error):
            out.update(result=result, error=error)
            done.set()

        w.rollout(done=finish, spec_fn=lambda: spec, steps=12, seed=0, on_step=on_step)
        assert done.wait(300) and out["error"] is None
        assert alphas[0] == 0 and alphas[-1] > alphas[0] and max(alphas) <= 8
    finally:
        w.shutdown()


def test_a_new_target_mid_rollout_continues_the_controller(tiny_model, tiny_dir, libero_assets):
    """The dashboard's target-speed slider rewrites the spec's ratio; the live controller keeps its α (no restart
    at the start α) and from then on steers toward the new target."""
    from app.worker import RolloutWorker

    w = RolloutWorker(tiny_model)
    loaded = threading.Event()
    w.load(done=lambda sim, err: loaded.set(), suite="libero_object", task=0, init=0, seed=0, image_size=64)
    assert loaded.wait(180)
    try:
        spec = {"now": f"target:3(dir:L1:v={tiny_dir}@0)[ref=50,max=8]"}  # far too fast a goal: α climbs
        alphas, done, out = [], threading.Event(), {}

        def on_step(rec, poses, frame, live):
            alphas.append(live.controllers[0].alpha_now)
            if rec["step"] == 15:
                spec["now"] = f"target:0.001(dir:L1:v={tiny_dir}@0)[ref=50,max=8]"  # far too slow: α falls

        def finish(result, error):
            out.update(result=result, error=error)
            done.set()

        w.rollout(done=finish, spec_fn=lambda: spec["now"], steps=40, seed=0, on_step=on_step)
        assert done.wait(300) and out["error"] is None
        top = max(alphas[:16])
        assert top == 8  # climbed to the bound
        # Chunk 16 reads the new spec: the controller carries α 8 (a restart would hold the start α 0 for a
        # chunk) and moves it at once towards the new, far too slow goal by gain x the clipped log error.
        assert alphas[16] == pytest.approx(top - 10.0)
        assert alphas[-1] < top
    finally:
        w.shutdown()


def test_the_dashboard_and_vlalens_rollout_run_one_controller(tiny_model, tiny_smolvla_dir, tiny_dir, tmp_path,
                                                              libero_assets, capsys):
    """The same `target:` spec from the same init and seed through the dashboard's worker and through
    `vlalens rollout`: one rollout loop, so the same α at every chunk, the same step table, and the
    controller's metrics and the direction's hash in both."""
    import json

    import pandas as pd

    from app.worker import RolloutWorker
    from core.cli import main

    spec = f"target:3(dir:L1:v={tiny_dir}@0)[ref=50,max=8]"
    assert main(["rollout", "--model", str(tiny_smolvla_dir), "--suite", "libero_object", "--task", "0",
                 "--init", "0", "--seed", "3", "--steps", "12", "--steer", spec, "--out", str(tmp_path / "cli.parquet"),
                 "--json"]) == 0
    cli_metrics = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    cli = pd.read_parquet(tmp_path / "cli.parquet")

    w = RolloutWorker(tiny_model)
    out, done = {}, threading.Event()
    w.load(suite="libero_object", task=0, init=0, seed=3)
    w.rollout(done=lambda r, e: (out.update(result=r, error=e), done.set()), spec_fn=lambda: spec, steps=12, seed=3,
              init=0)
    try:
        assert done.wait(300) and out["error"] is None, out.get("error")
    finally:
        w.shutdown()
    ro, _ = out["result"]
    dash = ro.steps.drop(columns="rollout_id")
    cli = cli.drop(columns="rollout_id")
    chunk_starts = dash.index[dash["chunk_start"]]
    assert len(chunk_starts) >= 3  # the controller acts on chunks 2.. (chunk 1 has no speed yet)
    assert dash.loc[chunk_starts, "alpha"].tolist() == cli.loc[chunk_starts, "alpha"].tolist()
    assert dash["alpha"].iloc[-1] > 0  # far too fast a goal: α climbed
    pd.testing.assert_frame_equal(dash, cli, check_exact=False, rtol=1e-6, atol=1e-9)
    for key in ("tracking_error", "alpha_mean", "target_speed"):
        assert ro.metrics[key] == pytest.approx(cli_metrics[key])
    assert ro.provenance["vector_sha256"] and ro.spec_history == [(0, spec)]
