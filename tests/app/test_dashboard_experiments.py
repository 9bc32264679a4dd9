"""The dashboard's compare, sweep and export buttons call core (core.experiments.compare / .export):
the real tiny checkpoint in a real LIBERO env, no browser (the wiring, not the widgets)."""

import json
import time

import pytest

from app.headless import free_port
from core.experiments.compare import read_pairs
from core.experiments.store import ResultStore

STEPS = 4


@pytest.fixture(scope="module")
def app(tiny_model, tmp_path_factory, libero_assets):
    from app.server import Dashboard

    d = Dashboard(tiny_model, port=free_port(), steps=STEPS, face_budget=2000, whatif=False,
                  export_dir=tmp_path_factory.mktemp("dash"))
    t0 = time.time()
    while "ready" not in d.controls.status.content:
        assert time.time() - t0 < 240, d.controls.status.content
        time.sleep(0.5)
    yield d
    d.close()


def _finish(app, start):
    app.done_event.clear()
    start()
    assert app.done_event.wait(300), app.controls.status.content
    assert "failed" not in app.controls.status.content and "stopped" not in app.controls.status.content, \
        app.controls.status.content


def test_compare_then_export_writes_the_pair_as_one_video(app):
    app.controls.load_spec("add:L1:3@0")
    _finish(app, app.compare)
    cmp = app.last_compare
    assert cmp.spec == "add:L1:3@0" and cmp.deltas["mean_disp"] == 0.0  # α 0: identical, as in core
    assert read_pairs(app.results_dir)[-1]["steered"] == cmp.ids[1]
    assert sorted(ResultStore(app.results_dir).rollouts()["condition"]) == ["baseline", "steered"]
    assert "Δ" in app.metrics.delta.content
    app.export()
    out = app.export_dir / cmp.ids[1]
    man = json.loads((out / "manifest.json").read_text())
    assert man["spec"] == "add:L1:3@0" and {"policy_view.gif", "policy_view.mp4"} <= set(man["files"])
    assert man["provenance"]["policy_sha256"]
    assert (app.export_dir / f"compare-{cmp.ids[0]}-{cmp.ids[1]}" / "side_by_side.mp4").stat().st_size > 0


def test_compare_with_random_controls_ranks_the_steer_among_them(app):
    """"random controls" 2: compare runs the pair and two matched random rollouts, live, into the store;
    the delta table ranks the steered rollout among them. A spec without a control runs the pair alone."""
    app.whatif.random_controls.value = 2
    try:
        app.controls.load_spec("clamp:L1:3@20")
        _finish(app, app.compare)
        cmp = app.last_compare
        assert cmp.control_specs == ["random:L1@20#0", "random:L1@20#1"] and len(cmp.control_metrics) == 2
        df = ResultStore(app.results_dir).rollouts()
        assert sorted(df.loc[df["condition"] == "control", "draw"]) == [0, 1]
        assert "steered above" in app.metrics.delta.content and "/2" in app.metrics.delta.content
        app.controls.load_spec('prompt:"go "')  # a prompt has no matched control
        _finish(app, app.compare)
        assert app.last_compare.control_specs == [] and "steered above" not in app.metrics.delta.content
    finally:
        app.whatif.random_controls.value = 0


def test_sweep_goes_through_the_result_store(app):
    app.controls.load_spec("add:L1:3@2")
    _finish(app, app.sweep)
    df = ResultStore(app.results_dir).rollouts()
    swept = df[df["condition"] == "multiplier"]
    assert sorted(swept["spec"]) == sorted(["add:L1:3@0", "add:L1:3@1", "add:L1:3@2", "add:L1:3@4"])
    assert "vlalens-sweep" in app.controls.report.content and "×2" in app.controls.report.content


def test_saliency_overlay_drawn_at_chunk_starts_within_its_budget(app):
    """The camera overlay computes core's saliency map of the Effect tab's metric in the rollout's thread:
    the first chunk start gets a map, the caption names it and its cost, further maps keep to the budget,
    and off means no maps."""
    cam = app.camera
    cam.overlay.value = False
    _finish(app, app.run)
    assert cam.maps == 0 and cam.caption.content == ""
    cam.overlay.value, cam.method.value = True, "occlusion"
    _finish(app, app.run)
    assert cam.maps >= 1
    assert "occlusion map of speed at step 0" in cam.caption.content and "≤ 25%" in cam.caption.content
    cam.method.value, steps = "gradient", app.controls.steps.value
    app.controls.steps.value = 40  # 10 chunk starts
    try:
        _finish(app, app.run)  # the first gradient map is drawn at once, to learn its cost
        drawn = cam.maps
        _finish(app, app.run)
    finally:
        app.controls.steps.value = steps
    assert cam.maps > drawn and cam._map_s <= 0.25 * app.last[0].timing["total_s"] + 1e-3
    cam.overlay.value = False


def test_the_effect_tabs_scan_runs_ten_random_directions(app, tiny_model, tmp_path):
    """The Effect tab's direction scan as its button runs it (Dashboard._scan in the worker, at the current
    frame): at least 10 random directions per layer, and the panel shows the best layer's rank p."""
    import threading

    import torch

    from core.analysis.directions import Direction, save_direction

    g = torch.Generator().manual_seed(0)
    d = Direction({l: torch.randn(tiny_model.info.d_model, generator=g) for l in tiny_model.info.steerable_vlm_layers})
    path = str(save_direction(d, tmp_path / "tiny.safetensors"))
    got, ready = [], threading.Event()

    def done(df, error=None):
        got.append((df, error))
        app.effect.show_scan(df, error)
        ready.set()

    app._scan(path, "speed", done)
    assert ready.wait(300), app.controls.status.content
    df, error = got[0]
    assert error is None, error
    assert df.attrs["n_random"] >= 10 and df.attrs["positions"] == "text"
    assert f"against {df.attrs['n_random']} random directions" in app.effect.scan_out.content
    assert "rank p = " in app.effect.scan_out.content


def test_steer_towards_builds_the_objects_direction_here_and_adds_its_best_layer(app, monkeypatch, tmp_path):
    """The task panel's "steer towards milk": the Effect tab's metric becomes toward:milk, the direction is built
    at this frame (the instruction naming the milk against the task's own), saved, scanned, and its best layer
    added to the steering at the text tokens."""
    monkeypatch.setenv("VLALENS_CACHE", str(tmp_path))  # the direction is saved in a user dir of its own here
    assert app.controls.towards.options == ("alphabet soup", "salad dressing", "cream cheese", "milk", "tomato sauce",
                                            "butter")
    app.controls.load_spec("none")
    app.effect.steer_towards("milk")
    t0 = time.time()
    while "toward_milk" not in app.controls.current_spec():
        assert time.time() - t0 < 300 and "failed" not in app.effect.scan_out.content, app.effect.scan_out.content
        time.sleep(0.5)
    assert app.effect.metric.value == "toward:milk"
    spec = app.controls.current_spec()
    assert spec.startswith("dir:L") and spec.endswith(":v=toward_milk@5[pos=text]"), spec
    assert "toward_milk (toward:milk) against 10 random directions" in app.effect.scan_out.content
    assert (tmp_path / "directions" / "toward_milk.json").exists()
    app.controls.load_spec("none")


def test_fetch_names_an_object_of_the_scene_and_the_rollout_reports_it(app):
    """The task panel's fetch buttons: the scene's objects once loaded; one sets the instruction, the next
    rollout runs with it (named in its metrics, said in the status line); the task's own clears it."""
    c = app.controls
    assert c.fetch.options == ("task's own", "alphabet soup", "salad dressing", "cream cheese", "milk",
                               "tomato sauce", "butter")
    # The Effect tab offers the same objects as toward:OBJ metrics beside the manner ones.
    assert app.effect.metric.options[-6:] == ("toward:alphabet_soup", "toward:salad_dressing", "toward:cream_cheese",
                                              "toward:milk", "toward:tomato_sauce", "toward:butter")
    c.name_object("milk")
    try:
        assert c.instruction.value == "pick up the milk and place it in the basket"
        assert "pick up the milk and place it in the basket" in app.camera.text.content  # said at once
        _finish(app, app.run)
        ro = app.last[0]
        assert ro.metrics["named"] == "milk_1" and ro.instruction.startswith("pick up the milk")
        assert "placed: nothing" in c.status.content
        c.instruction.value = "pick up the ketchup and place it in the basket"
        _finish(app, app.run)
        assert app.last[0].metrics["named"] is None and "which this scene lacks" in c.status.content
    finally:
        c.name_object("task's own")
    assert c.instruction.value == "" and "pick up the alphabet soup" in app.camera.text.content
    _finish(app, app.run)
    assert app.last[0].metrics["named"] == "alphabet_soup_1"


def test_an_async_run_says_its_execution_and_rate(app):
    """The execution dropdown reaches the rollout loop: the done line names the mode and the live rate."""
    app.controls.load_spec("none")
    app.controls.execution.value = "async"
    try:
        _finish(app, app.run)
    finally:
        app.controls.execution.value = "sync"
    ro, _ = app.last
    assert ro.metrics["execution"].startswith("async") and ro.provenance["execution"] == ro.metrics["execution"]
    assert "steps/s, async" in app.controls.status.content, app.controls.status.content
    _finish(app, app.run)
    assert "steps/s, sync)" in app.controls.status.content and app.last[0].metrics["execution"] == "sync"


def test_a_failure_meter_draws_its_risk_line(app, tmp_path):
    """Knows → failure meter: the next rollout scores every chunk start with the saved meter (a meter file of
    the format `vlalens probe failure --save` writes) and the metrics chart gains its risk and threshold."""
    import numpy as np

    from core.analysis.failure import save_meter

    from core.hashes import policy_sha256

    d = app.model.info.d_model
    rng = np.random.default_rng(0)
    meter = {"mean": np.zeros(d), "scale": np.ones(d), "coef": rng.normal(size=d), "intercept": 0.0, "tau": 0.5,
             "eps": 0.1, "layers": [0], "group": "pooled", "policies": [policy_sha256(app.model)], "report": {}}
    save_meter(meter, tmp_path / "meter")
    save_meter({**meter, "policies": ["0" * 64]}, tmp_path / "other_policy")
    app.knows.meter_path.value = str(tmp_path / "meter")
    try:
        _finish(app, app.run)
        assert len(app.metrics.plot.data) == 6 and len(app.metrics.risk) == STEPS
        assert 0 < app.metrics.risk[-1] < 1 and "failure risk" in app.metrics.summary.content
        app.knows.meter_path.value = str(tmp_path / "missing")
        app.run()
        assert "failure meter" in app.controls.status.content and "missing" in app.controls.status.content
        app.knows.meter_path.value = str(tmp_path / "other_policy")
        app.run()  # refused before anything runs: another policy's meter scores nothing here
        assert "fitted on policy 000000000000" in app.controls.status.content
    finally:
        app.knows.meter_path.value = ""
    _finish(app, app.run)
    assert len(app.metrics.plot.data) == 4  # no meter: the chart as before


def test_the_knows_tab_shows_probes_beside_their_controls(app, tmp_path):
    import numpy as np
    import pandas as pd

    from core.analysis.probes import ProbeTable, fit_probes

    rng = np.random.default_rng(0)
    X = rng.normal(size=(120, 8)).astype(np.float32)
    labels = pd.DataFrame({"rollout_id": np.repeat([f"r{i}" for i in range(12)], 10), "step": 0, "grasped": X[:, 0] > 0})
    table = ProbeTable(labels, {"L2.text": X, "L5.text": rng.normal(size=X.shape).astype(np.float32)})
    fit_probes(table, ["grasped"], groups=("text",), folds=3).to_csv(tmp_path / "probes.csv", index=False)
    app.knows.load_results(str(tmp_path))
    assert app.knows.label.value == "grasped" and app.knows.plot.visible
    assert "best selectivity: L2 text" in app.knows.note.content and "1 of 2 probes are no better" in app.knows.note.content
    app.knows.load_results(str(tmp_path / "nothing"))
    assert "does not exist" in app.knows.note.content
