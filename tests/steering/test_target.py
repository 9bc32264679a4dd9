"""The `target:` speed controller's update (core/steering/kinds/target.py), chunk by chunk with end-effector
paths of known speed, on the tiny real-architecture SmolVLA: the α step, the error clip, the speed floor, the
|α| bound, the rebuilt hook, and carry_from (a live re-aim keeps α and the measurement window)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from core.steering.spec import parse_spec

SPEC = "target:1.5(add:L1:5@0)[ref=4,gain=2,max=3]"  # goal 6 mm/step; α += 2·clip(ln(6 / s), −1, 1), |α| <= 3


def path(speeds: list[float], per_chunk: int = 4) -> list[np.ndarray]:
    """End-effector positions (m) before each step, moving along x at speeds[k] mm/step during chunk k."""
    eef = [np.zeros(3)]
    for s in speeds:
        for _ in range(per_chunk):
            eef.append(eef[-1] + np.array([s / 1000, 0, 0]))
    return eef


def controller(model, spec: str = SPEC):
    s = parse_spec(spec)[0]
    s.hooks(model)
    return s


def test_alpha_steps_by_the_clipped_log_error_within_the_bound(tiny_model):
    s = controller(tiny_model)
    eef = path([3, 6, 60, 3, 3, 3])  # half the goal, on it, 10x it, then too slow for three chunks
    s.on_chunk(0, eef)
    assert s.alpha_now == 0 and s.state.chunks == []  # the first chunk has no speed behind it
    a = 0.0
    for k, (speed, err) in enumerate([(3, math.log(2)), (6, 0.0), (60, -1.0), (3, math.log(2)), (3, math.log(2))]):
        s.on_chunk(4 * (k + 1), eef)
        a = a + 2 * err  # the error ln(1/10) of 10x the goal is clipped to −1
        assert s.alpha_now == pytest.approx(a, abs=1e-9), (k, speed)
        c = s.state.chunks[-1]
        assert (c["step"], c["alpha"]) == (4 * (k + 1), s.alpha_now)
        assert c["speed"] == pytest.approx(speed, rel=1e-9) and c["error"] == pytest.approx(speed / 6 - 1, rel=1e-9)
    assert a == pytest.approx(6 * math.log(2) - 2)  # 2.16
    s.on_chunk(24, eef)
    assert s.alpha_now == 3.0  # 2.16 + 2·ln2 = 3.55, bounded by max
    summary = s.summary()
    assert summary["alpha_final"] == 3.0 and summary["target_speed"] == 6
    assert summary["tracking_error"] == pytest.approx(np.mean([0.5, 0, 9, 0.5, 0.5, 0.5]), rel=1e-9)


def test_a_target_the_arm_cannot_reach_is_flagged_once_alpha_stays_pinned(tiny_model):
    """Too slow chunk after chunk: α climbs to its bound (3), and once it has stayed pinned there, still pushing,
    for REACH_CHUNKS chunks the target reads as out of reach; one chunk at the goal clears it. A bound that the
    error pulls away from (too fast at α = +3) is no pin."""
    from core.steering.kinds.target import REACH_CHUNKS

    s = controller(tiny_model)
    eef = path([3] * 8 + [6] + [60])  # half the goal for 8 chunks, then on it, then 10x it
    flagged = []
    for k in range(9):
        s.on_chunk(4 * k, eef)
        flagged.append(s.out_of_reach)
    # α after each measured chunk: 1.39, 2.77, then 3 (2.77 + 1.39 clipped) and pinned from then on
    assert [c["pinned"] for c in s.state.chunks] == [False, False] + [True] * 6
    assert flagged == [False] * (3 + REACH_CHUNKS - 1) + [True] * (9 - 3 - REACH_CHUNKS + 1)
    assert s.summary()["out_of_reach"] is True
    s.on_chunk(36, eef)  # on the goal: error 0, no push
    assert not s.state.chunks[-1]["pinned"] and not s.out_of_reach
    s.on_chunk(40, eef)  # 10x the goal: α falls from the bound
    assert s.alpha_now == pytest.approx(1.0) and not s.out_of_reach


def test_a_reachable_target_is_never_out_of_reach(tiny_model):
    s = controller(tiny_model)
    eef = path([3, 6, 6, 6, 6, 6])
    for k in range(7):
        s.on_chunk(4 * k, eef)
    assert not any(c["pinned"] for c in s.state.chunks) and s.summary()["out_of_reach"] is False


def test_a_standing_arm_reads_as_the_speed_floor(tiny_model):
    """s = 0 is read as ref/20 (0.2 mm/step here): with a goal of 0.4 the error is ln 2, inside the clip."""
    s = controller(tiny_model, "target:0.1(add:L1:5@0)[ref=4,gain=2,max=3]")
    eef = [np.zeros(3)] * 9
    s.on_chunk(0, eef)
    s.on_chunk(4, eef)
    assert s.alpha_now == pytest.approx(2 * math.log(2), abs=1e-9)
    assert s.state.chunks[-1]["speed"] == 0 and s.state.chunks[-1]["error"] == -1


def test_the_model_runs_the_inner_steer_at_the_alpha_reached(tiny_model):
    s = parse_spec(SPEC)[0]
    name = "vlm.L1.mlp.act"
    obs = tiny_model.example_observation()

    def neuron():
        with tiny_model.run_with_cache([name]) as cache:
            tiny_model.run_prefix(obs)
        return cache[name][0][0][:, 5]

    base = neuron()
    with tiny_model.hooks(s.hooks(tiny_model)):
        eef = path([3])
        s.on_chunk(0, eef)
        s.on_chunk(4, eef)
        moved = neuron() - base
    assert s.alpha_now == pytest.approx(2 * math.log(2))
    torch.testing.assert_close(moved, torch.full_like(moved, s.alpha_now), atol=1e-5, rtol=1e-5)


def test_carry_from_keeps_alpha_and_the_window_of_the_same_inner_steer(tiny_model):
    old = controller(tiny_model)
    eef = path([3, 3, 3])
    for step in (0, 4, 8):
        old.on_chunk(step, eef)
    assert old.alpha_now == pytest.approx(4 * math.log(2))
    # a new target and a tighter bound for the same inner steer (its start α aside): α carried, clipped to ±max
    new = controller(tiny_model, "target:0.25(add:L1:5@0.5)[ref=4,gain=2,max=2]")
    assert new.carry_from(old)
    assert new.alpha_now == 2.0 and new.state.last == 8
    assert new.state.chunks == old.state.chunks and new.state.chunks is not old.state.chunks
    new.on_chunk(12, eef)  # the window runs on from old's last chunk start: 3 mm/step against a goal of 1
    assert new.state.chunks[-1]["speed"] == pytest.approx(3) and new.alpha_now == pytest.approx(2 - 2 * 1.0)
    assert len(old.state.chunks) == 2  # the old controller's record is its own

    other = controller(tiny_model, "target:1.5(add:L1:6@0)[ref=4,gain=2,max=3]")  # another neuron: a fresh start
    assert not other.carry_from(old) and other.alpha_now == 0 and other.state.last is None
    unhooked = parse_spec(SPEC)[0]  # before hooks(): nothing to carry into
    assert not unhooked.carry_from(old) and unhooked.alpha_now == 0


# ----- the twin reference (no ref=): each chunk against its unsteered twin ------------------------

TWIN = "target:0.5(add:L1:5@2)[gain=2,max=10]"  # half the unsteered speed; start α 2, prior gain 2


def executed(speeds: list[float], per_chunk: int = 4) -> list[np.ndarray]:
    """Actions whose translation has norm speeds[k] (action units) during chunk k."""
    return [np.array([s, 0, 0, 0, 0, 0, -1.0]) for s in speeds for _ in range(per_chunk)]


def twin_of(s, speed: float, per_chunk: int = 4) -> None:
    s.state.twin_xyz = np.tile([0.0, speed, 0.0], (per_chunk, 1))  # what twin_chunk keeps, as a norm


def test_twin_alpha_takes_a_newton_step_with_the_measured_slope(tiny_model):
    """r = executed ÷ twin translation; the slope ln r ÷ α is measured at each chunk (α ≥ 1), the gain is
    1 / its median, bounded to [gain/4, 4·gain]; a chunk whose twin barely moves holds α."""
    from core.steering.kinds.target import TWIN_FLOOR

    s = controller(tiny_model, TWIN)
    assert s.twin and s.format() == TWIN and math.isnan(s.summary()["target_speed"])
    eef, acts = path([1] * 4), executed([0.8, 0.4, 0.01, 0.3])
    s.on_chunk(0, eef, acts)
    assert s.alpha_now == 2 and s.state.chunks == []
    twin_of(s, 1.0)
    s.on_chunk(4, eef, acts)  # r = 0.8 at α = 2: slope ln 0.8 / 2 < 0 (the wrong side), not kept: prior gain 2
    assert s.state.slopes == [] and s.alpha_now == pytest.approx(2 + 2 * math.log(0.5 / 0.8))
    c = s.state.chunks[-1]
    assert c["ratio"] == pytest.approx(0.8) and c["error"] == pytest.approx(0.8 / 0.5 - 1) and c["gain"] == 2
    a = s.alpha_now  # 1.06, on the slow side now: r = 0.4 measures slope ln 0.4 / 1.06 < 0 again; so flip a sign
    s.state.alpha = -a  # (a +α slow steer would be wrong; here the step itself is what is checked)
    twin_of(s, 1.0)
    s.on_chunk(8, eef, acts)  # r = 0.4 at α = −1.06: slope = ln 0.4 / −1.06 = 0.864 > 0, gain 1/0.864 = 1.16
    slope = math.log(0.4) / -a
    assert s.state.slopes == [pytest.approx(slope)]
    assert s.alpha_now == pytest.approx(-a + (1 / slope) * math.log(0.5 / 0.4))
    held = s.alpha_now
    twin_of(s, TWIN_FLOOR / 2)
    s.on_chunk(12, eef, acts)  # the twin stands: α holds, the chunk's error is not counted
    assert s.alpha_now == held and math.isnan(s.state.chunks[-1]["error"])
    assert s.summary()["tracking_error"] == pytest.approx(np.mean([0.6, 0.2]))


def test_twin_gain_is_bounded_by_the_prior(tiny_model):
    s = controller(tiny_model, TWIN)
    eef, acts = path([1] * 2), executed([1.001, 1.001])
    s.on_chunk(0, eef, acts)
    twin_of(s, 1.0)
    s.on_chunk(4, eef, acts)  # r = 1.001 at α = 2: a slope of 5e-4 would mean a gain of 2000
    assert s.state.chunks[-1]["gain"] == 2 * 4


def test_a_chunk_without_its_twin_is_refused(tiny_model):
    s = controller(tiny_model, TWIN)
    eef, acts = path([1] * 2), executed([1, 1])
    s.on_chunk(0, eef, acts)
    with pytest.raises(RuntimeError, match="without their twin"):
        s.on_chunk(4, eef, acts)


def test_a_fixed_ref_controller_carried_into_a_twin_one_measures_from_the_next_chunk(tiny_model):
    """The dashboard's ref box set to 0 mid-rollout: the twin controller keeps the α reached but starts its
    window at the next chunk (the running one has no twin), instead of failing for the missing twin."""
    old = controller(tiny_model)
    eef = path([3, 3, 3])
    for step in (0, 4):
        old.on_chunk(step, eef)
    new = controller(tiny_model, "target:0.5(add:L1:5@0)[gain=2,max=3]")
    assert new.carry_from(old) and new.alpha_now == old.alpha_now and new.state.last is None
    acts = executed([0.5, 0.5, 0.5])
    new.on_chunk(8, eef, acts)  # opens the window: no update, no error
    assert new.alpha_now == old.alpha_now and len(new.state.chunks) == len(old.state.chunks)
    twin_of(new, 1.0)
    new.on_chunk(12, eef, acts)  # r = 0.5 = the ratio: on target
    assert new.state.chunks[-1]["error"] == pytest.approx(0.0, abs=1e-12)


def test_twin_rollout_compares_each_chunk_with_its_unsteered_twin(embedded_model, libero_assets):
    """A real rollout: at α = 0 the twin is the executed chunk (same observation, same start noise), so the
    first measured ratio is 1 and α moves by gain·ln(ratio); the twin's pass counts no hook fires."""
    from core.experiments.rollout import run_rollout
    from core.sim.libero import policy_sim

    sim = policy_sim(embedded_model.info, "libero_object", 0, 0, seed=0)
    try:
        r = run_rollout(embedded_model, sim, "target:0.7(add:L1:5@0)", steps=24, seed=0, init=0,
                        record_poses=False)
    finally:
        sim.close()
    assert math.isnan(r.metrics["target_speed"]) and np.isfinite(r.metrics["tracking_error"])
    alpha = r.steps["alpha"].to_numpy()
    assert (alpha[:8] == 0).all() and alpha[8:16] == pytest.approx(10 * math.log(0.7))
    starts = r.steps[r.steps["chunk_start"]]
    assert (starts["hooks_fired"] == 1).all()  # one prefix pass per chunk: the twin's is not counted
