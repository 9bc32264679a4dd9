"""Same machine + same torch thread count + same seed → a steered SAE rollout replays bit for bit (the
unsteered and α = 0 cases are in test_rollout.py). Across machines nothing is promised: see the README."""

import pytest

from core.experiments.rollout import run_rollout

STEPS = 24  # three chunks: the steer's effect feeds back through the closed loop
SPEC = "sae:L16:v=open_close@16"


@pytest.fixture(scope="module")
def sim(embedded_model):
    import torch

    from core.sim.libero import policy_sim

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    s = policy_sim(embedded_model.info, "libero_object", 0, 0, seed=0)
    yield s
    s.close()
    torch.set_num_threads(before)


def test_steered_sae_rollout_is_bit_identical_when_rerun(embedded_model, sim):
    a = run_rollout(embedded_model, sim, SPEC, steps=STEPS, seed=0, init=0, record_poses=False, rollout_id="x")
    b = run_rollout(embedded_model, sim, SPEC, steps=STEPS, seed=0, init=0, record_poses=False, rollout_id="x")
    base = run_rollout(embedded_model, sim, None, steps=STEPS, seed=0, init=0, record_poses=False, rollout_id="x")
    assert a.fired == {"vlm.L16.resid_post": STEPS // 8}  # the edit ran once per chunk
    assert a.steps.equals(b.steps)  # every action, position and gripper value, bit for bit
    assert {k: v for k, v in a.metrics.items() if k != "wall_s"} == {k: v for k, v in b.metrics.items() if k != "wall_s"}
    cols = [f"action_{i}" for i in range(7)]
    assert not a.steps[cols].equals(base.steps[cols])  # and the steer did change the actions
