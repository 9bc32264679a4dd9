"""Neuron clamp/add semantics on a small real-architecture SmolVLA, and random-cluster draws."""

from __future__ import annotations

import torch

from core.steering import apply_steers, steered_instruction
from core.steering.neurons import resolve_random
from core.steering.spec import parse_spec


def cached_act(model, obs, spec=None, name="vlm.L1.mlp.act"):
    with apply_steers(model, spec):
        with model.run_with_cache([name]) as cache:
            model.reset()
            torch.manual_seed(0)
            model.select_action(obs)
    return cache[name][0]


def test_add_adds_alpha_at_chosen_indices_only(tiny_model):
    obs = tiny_model.example_observation()
    base = cached_act(tiny_model, obs)
    out = cached_act(tiny_model, obs, "add:L1:3,L1:4@-2.5")
    torch.testing.assert_close(out[..., [3, 4]], base[..., [3, 4]] - 2.5)
    keep = [i for i in range(base.shape[-1]) if i not in (3, 4)]
    assert torch.equal(out[..., keep], base[..., keep])


def test_last_position_only(tiny_model):
    obs = tiny_model.example_observation()
    base = cached_act(tiny_model, obs)
    out = cached_act(tiny_model, obs, "clamp:L1:3@9[pos=last]")
    assert out[0, -1, 3] == 9 and torch.equal(out[0, :-1], base[0, :-1])


def test_step_window_gates_the_edit(tiny_model):
    m = tiny_model
    obs = m.example_observation()
    base = cached_act(m, obs)
    with apply_steers(m, "clamp:L1:3@9[steps=5-10]"):
        with m.run_with_cache(["vlm.L1.mlp.act"]) as cache:
            for step in (0, 5):
                m.reset()
                torch.manual_seed(0)
                m.select_action(obs, step=step)
    assert torch.equal(cache["vlm.L1.mlp.act"][0], base)
    assert torch.all(cache["vlm.L1.mlp.act"][1][..., 3] == 9)


def test_random_draws_are_seeded_distinct_and_matched(tiny_model):
    (s,) = parse_spec("random:L1,L1,L2@5#4")
    a, b = resolve_random(tiny_model, s), resolve_random(tiny_model, s)
    assert a == b and [r.layer for r in a.neurons] == [1, 1, 2]
    assert len({(r.layer, r.index) for r in a.neurons}) == 3
    draws = {resolve_random(tiny_model, parse_spec(f"random:3@5#{k}")[0]).neurons for k in range(20)}
    assert len(draws) == 20
    assert all(r.layer <= tiny_model.info.n_vlm_layers - 2 for d in draws for r in d)


def test_prompt_steer_prepends_text():
    assert steered_instruction("put the bowl on the plate", 'prompt:"move fast, "') == \
        "move fast, put the bowl on the plate"
    assert steered_instruction("x", "clamp:L1:1@1") == "x"
