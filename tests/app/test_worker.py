"""The rollout worker thread: owns the env, runs rollouts off the caller's thread, stops within 1 s,
and picks up a changed spec at the next action chunk."""

import threading
import time

import pytest


@pytest.fixture(scope="module")
def worker(tiny_model, libero_assets):
    from app.worker import RolloutWorker

    w = RolloutWorker(tiny_model)
    loaded = threading.Event()
    w.load(done=lambda sim, err: loaded.set(), suite="libero_object", task=0, init=0, seed=0, image_size=64)
    assert loaded.wait(180)
    assert w.sim is not None and w.sim._thread == w.thread.ident  # the env lives in the worker thread
    yield w
    w.shutdown()
    assert not w.thread.is_alive()


def _submit(worker, **kw):
    out, done = {}, threading.Event()

    def finish(result, error):
        out.update(result=result, error=error)
        done.set()

    worker.rollout(done=finish, **kw)
    return out, done


def test_rollout_runs_in_the_worker_and_alpha_changes_at_chunk_boundaries(worker):
    spec = {"s": "clamp:L1:3@5"}
    seen_threads, chunk_steps = set(), []

    def on_step(rec, poses, frame, live):
        seen_threads.add(threading.get_ident())
        if rec["chunk_start"]:
            chunk_steps.append(rec["step"])
        if rec["step"] == 1:
            spec["s"] = "clamp:L1:3@-2"  # moved mid-chunk: must wait for the next chunk

    out, done = _submit(worker, spec_fn=lambda: spec["s"], steps=10, seed=1, on_step=on_step)
    assert done.wait(120), "rollout did not finish"
    assert out["error"] is None
    ro, extras = out["result"]
    assert seen_threads == {worker.thread.ident}
    assert len(ro.steps) == 10 and ro.spec == "clamp:L1:3@5"
    chunk = worker.model.info.n_action_steps
    assert extras["spec_history"] == [(0, "clamp:L1:3@5"), (chunk, "clamp:L1:3@-2")]
    assert chunk_steps[:2] == [0, chunk]
    assert extras["frames"] and extras["frames"][0].dtype.name == "uint8"


def test_stop_takes_effect_within_a_second(worker):
    started = threading.Event()
    out, done = _submit(worker, spec_fn=lambda: "none", steps=500, seed=0,
                        on_step=lambda rec, *a: started.set() if rec["step"] >= 2 else None)
    assert started.wait(120)
    t0 = time.perf_counter()
    worker.stop()
    assert done.wait(5)
    assert time.perf_counter() - t0 < 1.0
    ro, _ = out["result"]
    assert ro.stopped and len(ro.steps) < 500


def test_bad_spec_reports_an_error_and_the_worker_lives_on(worker):
    out, done = _submit(worker, spec_fn=lambda: "clamp:L99:1@5", steps=3)
    assert done.wait(60)
    assert "out of range" in out["error"]
    out, done = _submit(worker, spec_fn=lambda: "none", steps=2)
    assert done.wait(60) and out["error"] is None


def test_side_jobs_run_between_steps_of_a_rollout_without_its_hooks(worker):
    """A what-if preview during a rollout: it runs in the worker thread between two control steps, sees
    the bare model (the live steer's hooks are off meanwhile), and only the latest request per key runs."""
    ran, started = [], threading.Event()
    release = threading.Event()

    def on_step(rec, *a):
        if rec["step"] == 2:
            started.set()
            assert release.wait(30)

    out, done = _submit(worker, spec_fn=lambda: "clamp:L1:3@50", steps=12, seed=0, on_step=on_step)
    assert started.wait(120)

    def probe(tag):
        def fn(w):
            with w.model.run_with_cache(["vlm.L1.mlp.act"]) as cache:
                w.model.run_prefix(w.observation())
            return tag, threading.get_ident(), float(cache["vlm.L1.mlp.act"][-1][..., 3].abs().max()), w.sim.steps
        return fn

    got = threading.Event()
    worker.side("probe", probe("old"), lambda r, e: ran.append(("old", r, e)))
    worker.side("probe", probe("new"), lambda r, e: (ran.append(("new", r, e)), got.set()))
    release.set()
    assert got.wait(60) and done.wait(120)
    assert [r[0] for r in ran] == ["new"]  # the superseded request never ran
    _, (tag, thread, act, step), err = ran[0]
    assert err is None and thread == worker.thread.ident and 3 <= step < 12  # mid-rollout, in the worker
    assert act != 50.0  # the clamp to 50 was not applied to the side job's pass
    ro, extras = out["result"]
    assert out["error"] is None and len(ro.steps) == 12
    assert extras["spec_history"] == [(0, "clamp:L1:3@50")]  # suspending did not log a spec change


def test_stop_drops_queued_rollouts_keeps_side_jobs_and_says_when_nothing_runs(worker):
    """What the dashboard's status reads: `running()` while a job runs or a rollout waits, and a stop
    hands back the queued rollouts it dropped (never started) while loads and side jobs stay queued."""
    started, release, side_ran = threading.Event(), threading.Event(), threading.Event()
    worker.call(lambda w: (started.set(), release.wait(30)))
    assert started.wait(60) and worker.running()
    out, done = _submit(worker, spec_fn=lambda: "none", steps=2)  # queued behind the call
    worker.side("probe", lambda w: 1, lambda r, e: side_ran.set())
    dropped = worker.stop()
    release.set()
    assert [j.kind for j in dropped] == ["rollout"] and dropped[0].done is not None
    assert side_ran.wait(30) and not done.wait(2)  # the side job ran; the dropped rollout never started
    t0 = time.time()
    while worker.running():
        assert time.time() - t0 < 30, "worker still busy"
        time.sleep(0.05)
    assert worker.stop() == []  # nothing running, nothing queued
