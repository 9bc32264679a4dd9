"""Closed-loop rollouts with the real embedded model in a real LIBERO env (8 steps = one chunk; the shared
baseline runs 3 chunks, so that a steer's effect could feed back through the sim into the next chunks)."""

import threading

import numpy as np
import pytest

from core.experiments.rollout import rollout_metrics, run_rollout

CHUNK = 8  # the embedded model's n_action_steps: one policy call per 8 steps
STEPS = 3 * CHUNK


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def sim(embedded_model, libero_assets):
    from core.sim.libero import policy_sim

    s = policy_sim(embedded_model.info, "libero_object", 0, 0, seed=0)  # what the policy reads: one 128 px camera
    yield s
    s.close()


@pytest.fixture(scope="module")
def base(embedded_model, sim):
    return run_rollout(embedded_model, sim, None, steps=STEPS, seed=5, init=1, rollout_id="base")


@pytest.mark.parametrize("spec,hook", [("add:L25:1187@0", "vlm.L25.mlp.act"),  # a neuron steer
                                       ("sae:L16:v=open_close@0", "vlm.L16.resid_post")])  # an SAE-vector steer
def test_alpha_zero_is_bit_identical(embedded_model, sim, base, spec, hook):
    """α = 0 over a full 3-chunk closed-loop rollout: the hook runs at every chunk and the step table
    (actions, eef, gripper, every chunk after the sim has fed the first one back) equals the baseline's."""
    r = run_rollout(embedded_model, sim, spec, steps=STEPS, seed=5, init=1, rollout_id="base")
    assert r.fired == {hook: STEPS // CHUNK}  # the hook really ran, once per chunk...
    cols = [c for c in base.steps.columns if c != "hooks_fired"]
    assert base.steps[cols].equals(r.steps[cols])  # ...and changed nothing, bit for bit
    assert base.poses.equals(r.poses)
    assert r.steps["hooks_fired"].sum() == STEPS // CHUNK and base.steps["hooks_fired"].sum() == 0
    assert {k: v for k, v in base.metrics.items() if k != "wall_s"} == {k: v for k, v in r.metrics.items() if k != "wall_s"}


def test_records_and_metrics(sim, base):
    s = base.steps
    assert len(s) == STEPS and list(s["step"]) == list(range(STEPS))
    assert sim.cameras == ("image",) and sim.image_size == 128  # rendered as the policy was trained
    assert s["chunk_start"].tolist() == ([True] + [False] * (CHUNK - 1)) * (STEPS // CHUNK)
    for c in ["rollout_id", "t", "eef_x", "eef_y", "eef_z", "gripper_open", "gripper_cmd", "success_so_far",
              *[f"action_{i}" for i in range(7)], "qpos_0"]:
        assert c in s.columns, c
    assert s["gripper_open"].between(0, 1).all() and np.allclose(s["gripper_cmd"], s["action_6"])
    # Poses: every body at the initial state (step -1) and after each step.
    assert sorted(base.poses["step"].unique()) == list(range(-1, STEPS))
    sim.reset(init=1, seed=5)
    eef = np.vstack([sim.eef_pos, s[["eef_x", "eef_y", "eef_z"]].to_numpy()])
    expect = rollout_metrics(eef, s["gripper_cmd"].to_numpy(), bool(s["success_so_far"].iloc[-1]))
    assert {k: base.metrics[k] for k in expect} == expect
    assert base.metrics["mean_disp"] > 0 and base.metrics["wall_s"] > 0
    assert base.metrics["named"] == "alphabet_soup_1" and base.metrics["placed"] is None and base.note == ""
    assert abs(base.metrics["object_lift"]) < 0.005  # three chunks from the start: nothing picked up yet


def test_the_grasp_meter_reads_a_pick_as_the_scripted_expert_makes_it(sim):
    """GraspMeter on the scripted expert's own pick of the milk: the gripper is first told to close within 1.5 cm
    of the carton (the expert's 8 mm, read one step on), and the carton then rises by about the lift height."""
    from core.experiments.rollout import GraspMeter
    from core.sim.scripted import ScriptedExpert

    sim.reset(init=0, seed=0)
    sim.instruct("pick up the milk and place it in the basket")
    expert, meter = ScriptedExpert(sim, obj="milk_1", lift_height=0.15), GraspMeter(sim, "milk_1")
    while expert.phase != "carry":
        action = expert.act()
        sim.step(action)
        meter.step(sim.eef_pos, action[6])
    m = meter.metrics()
    assert m["close_offset"] < 0.015 and 0.1 < m["object_lift"] < 0.2 and 0 < m["close_height"] < 0.1
    for fixture in (None, "wooden_cabinet_1"):  # no named object, or one that is no movable object of the scene
        assert GraspMeter(sim, fixture).metrics() == {"object_lift": None, "close_offset": None, "close_height": None}
    sim.instruct(None)


def test_the_instruction_names_the_goal_and_an_absent_object_is_said(embedded_model, sim):
    r = run_rollout(embedded_model, sim, None, steps=2, seed=0, init=0, record_poses=False,
                    instruction="pick up the milk and place it in the basket")
    assert r.metrics["named"] == "milk_1" and r.note == "" and r.instruction.startswith("pick up the milk")
    r = run_rollout(embedded_model, sim, None, steps=2, seed=0, init=0, record_poses=False,
                    instruction="pick up the ketchup and place it in the basket")
    assert r.metrics["named"] is None and not r.metrics["success"]
    assert r.note.startswith("the instruction names 'ketchup', which this scene lacks (its objects: alphabet soup, ")
    r = run_rollout(embedded_model, sim, None, steps=2, seed=0, init=0, record_poses=False)  # back to its own
    assert r.metrics["named"] == "alphabet_soup_1" and sim.instruction.startswith("pick up the alphabet soup")


def test_stop_event_and_on_step(embedded_model, sim):
    stop, seen = threading.Event(), []

    def on_step(rec, poses):
        seen.append(rec["step"])
        assert "eef_z" in rec and poses
        if rec["step"] == 2:
            stop.set()

    r = run_rollout(embedded_model, sim, "clamp:L25:1187@5", steps=STEPS, seed=1, on_step=on_step, stop_event=stop,
                    record_poses=False)
    assert r.stopped and seen == [0, 1, 2] and len(r.steps) == 3 and r.poses is None


def test_past_success_runs_every_step_with_success_latched(embedded_model, sim):
    """stop_at_success=False (the dashboard's demo that runs until stopped, `vlalens rollout --past-success`):
    all the steps run, success stays True once reached, and the metrics say the rollout ran on."""
    steps = 240  # the unsteered policy places the object at step ~175 from init 2 (AMD EPYC, 2026-12-22)
    finals = []
    r = run_rollout(embedded_model, sim, None, steps=steps, seed=0, init=2, record_poses=False, stop_at_success=False,
                    on_step=lambda rec, poses: finals.append(rec["final"]))
    done = r.steps["success_so_far"].to_numpy()
    assert done.any(), "no success within 240 steps: nothing here shows the rollout running past one"
    first = int(done.argmax())
    assert first < steps - 1 and done[first:].all() and len(r.steps) == steps
    assert r.metrics["success"] and r.metrics["stop_at_success"] is False
    assert finals == [False] * (steps - 1) + [True]  # the success step does not end this rollout: the last does


@pytest.mark.parametrize("kw, msg", [(dict(steps=0), "steps=0"), (dict(steps=2.5), "steps=2.5"),
                                     (dict(seed=-1), "seed=-1"), (dict(on_step=3), "not callable")])
def test_bad_arguments(embedded_model, sim, kw, msg):
    with pytest.raises(ValueError, match=msg):
        run_rollout(embedded_model, sim, None, **{"steps": 4, **kw})


def test_bad_steer_fails_before_stepping(embedded_model, sim):
    with pytest.raises(IndexError, match="out of range"):
        run_rollout(embedded_model, sim, "clamp:L25:99999@5", steps=4)


def test_bad_steer_fails_before_a_sim_is_built(embedded_model, monkeypatch):
    import core.sim.libero as libero

    built = []
    monkeypatch.setattr(libero, "policy_sim", lambda *a, **k: built.append(a))  # a spy: must stay unused
    with pytest.raises(IndexError, match="out of range"):
        run_rollout(embedded_model, {"suite": "libero_object", "task": 0, "init": 0}, "clamp:L25:99999@5", steps=4)
    assert built == []


def test_a_saved_smolvla_checkpoint_runs_through_the_same_path(tiny_model, sim):
    """A real-architecture SmolVLA saved with save_pretrained (random weights, 4 layers) drives the
    same runner as the embedded model: LeRobot's observation format, its processors, our hooks."""
    with_hook = run_rollout(tiny_model, sim, "add:L1:3@0", steps=6, seed=0, init=0, record_poses=False)
    assert len(with_hook.steps) == 6 and np.isfinite(with_hook.metrics["mean_disp"])
    assert with_hook.fired == {"vlm.L1.mlp.act": 2}  # chunks of 4: new chunks at steps 0 and 4


def test_async_execution_runs_steered_and_says_so(embedded_model, sim):
    """The next chunk computed while the current one executes: every step gets an action, the steer's hook
    runs in every chunk, the chunks overlap (more chunks than a synchronous loop's 8-step replans would not
    need), and the result says it was not the synchronous policy execution. No hook survives the rollout."""
    r = run_rollout(embedded_model, sim, "add:L25:1187@2", steps=STEPS, seed=5, init=1, execution="async")
    assert len(r.steps) == STEPS and np.isfinite(r.steps[[f"action_{i}" for i in range(7)]].to_numpy()).all()
    assert r.metrics["execution"].startswith("async") and r.provenance["execution"] == r.metrics["execution"]
    assert r.fired == {"vlm.L25.mlp.act": r.metrics["async_chunks"]} and r.metrics["async_chunks"] >= STEPS // 16 + 1
    assert r.steps["chunk_start"].sum() == r.metrics["async_chunks"] and r.steps["chunk_start"].iloc[0]
    assert not embedded_model._hooks  # the pending chunk finished before the steer's hook was removed
    sync = run_rollout(embedded_model, sim, None, steps=CHUNK, seed=5, init=1)
    assert sync.metrics["execution"] == "sync" and "async_chunks" not in sync.metrics
    with pytest.raises(ValueError, match="execution='later' is invalid"):
        run_rollout(embedded_model, sim, None, steps=CHUNK, execution="later")


def test_async_chunks_merge_by_step():
    """A chunk computed from step k's observation holds steps k, k+1, ...: passed steps are dropped, queued ones
    blended 0.3 old + 0.7 new (LeRobot's weighted_average), the rest appended."""
    from core.experiments.async_chunks import AsyncChunks

    class Chunks:  # the model's predict_chunk contract: a [chunk, 7] array per observation
        def predict_chunk(self, obs, step=None, noise=None):
            return np.full((4, 7), float(obs["value"]))

    runner = AsyncChunks(Chunks(), chunk_size=4, threshold=0.5)
    assert runner.wants_observation(0)
    runner.submit({"value": 1}, 0)
    assert not runner.wants_observation(0)  # one chunk at a time
    assert runner.action(0)[0] == 1 and runner.action(1)[0] == 1
    assert runner.wants_observation(2)  # 2 of 4 left: at the threshold
    runner.submit({"value": 2}, 1)  # computed from step 1's observation, arriving at step 2
    runner.wait()
    assert runner.action(2)[0] == pytest.approx(0.3 * 1 + 0.7 * 2)  # step 1 dropped, step 2 blended
    assert runner.action(3)[0] == pytest.approx(1.7) and runner.action(4)[0] == 2  # step 4 appended
    runner.close()
    with pytest.raises(ValueError, match="threshold 1.5 is invalid"):
        AsyncChunks(Chunks(), 4, threshold=1.5)
