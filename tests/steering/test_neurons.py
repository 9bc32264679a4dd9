"""Neuron clamp/add semantics on a small real-architecture SmolVLA, and random-cluster draws."""

from __future__ import annotations

import torch

from core.steering import apply_steers, steered_instruction
from core.steering.kinds.random import RandomSteer  # noqa: F401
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
            for step in (4, 5, 10, 11):  # the range is inclusive: steps 5..10
                m.reset()
                torch.manual_seed(0)
                m.select_action(obs, step=step)
    acts = cache["vlm.L1.mlp.act"]
    assert torch.equal(acts[0], base) and torch.equal(acts[3], base)
    assert torch.all(acts[1][..., 3] == 9) and torch.all(acts[2][..., 3] == 9)


def test_random_draws_are_seeded_distinct_and_matched(tiny_model):
    (s,) = parse_spec("random:L1,L1,L2@5#4")
    a, b = s.resolve(tiny_model), s.resolve(tiny_model)
    assert a == b and [r.layer for r in a.neurons] == [1, 1, 2]
    assert len({(r.layer, r.index) for r in a.neurons}) == 3
    draws = {parse_spec(f"random:3@5#{k}")[0].resolve(tiny_model).neurons for k in range(20)}
    assert len(draws) == 20
    assert all(r.layer <= tiny_model.info.n_vlm_layers - 2 for d in draws for r in d)


def test_prompt_steer_prepends_text():
    assert steered_instruction("put the bowl on the plate", 'prompt:"move fast, "') == \
        "move fast, put the bowl on the plate"
    assert steered_instruction("x", "clamp:L1:1@1") == "x"


def test_signed_clamp_sets_minus_alpha(tiny_model):
    """`L1:3-` is the neuron's negative side: clamp writes -α there, +α at the unsigned neuron."""
    obs = tiny_model.example_observation()
    base = cached_act(tiny_model, obs)
    out = cached_act(tiny_model, obs, "clamp:L1:3-,L1:4@7")
    assert torch.all(out[..., 3] == -7) and torch.all(out[..., 4] == 7)
    keep = [i for i in range(base.shape[-1]) if i not in (3, 4)]
    assert torch.equal(out[..., keep], base[..., keep])
    added = cached_act(tiny_model, obs, "add:L1:3-@2[pos=last]")
    torch.testing.assert_close(added[0, -1, 3], base[0, -1, 3] - 2)
    assert torch.equal(added[0, :-1], base[0, :-1])


def test_same_neuron_with_both_signs_is_rejected(tiny_model):
    import pytest

    from core.steering.spec import SpecError

    with pytest.raises(SpecError, match="L1:3 is listed with both signs"):
        with apply_steers(tiny_model, "clamp:L1:3-,L1:3@7"):
            pass


def test_matched_random_reproduces_signs_and_old_meaning(tiny_model):
    signed = parse_spec("random:L1-,L2-,L0@5#3")[0].resolve(tiny_model)
    plain = parse_spec("random:L1,L2,L0@5#3")[0].resolve(tiny_model)
    assert [(r.layer, r.sign) for r in signed.neurons] == [(1, -1), (2, -1), (0, 1)]
    # Same seed, same neurons: the sign changes what is written, never which neurons are drawn.
    assert [(r.layer, r.index) for r in signed.neurons] == [(r.layer, r.index) for r in plain.neurons]
    assert all(r.sign == 1 for r in plain.neurons) and plain.op == "clamp"
    obs = tiny_model.example_observation()
    out = cached_act(tiny_model, obs, "random:L1-@6#0")
    (ref,) = parse_spec("random:L1-@6#0")[0].resolve(tiny_model).neurons
    assert torch.all(out[..., ref.index] == -6)


def test_concept_resolves_to_signed_top_neurons_of_steerable_layers(tiny_model):
    from core.analysis.concepts import cluster
    from core.analysis.vocab import project_all
    from core.steering.spec import resolve_spec

    n = tiny_model.info.n_vlm_layers
    (c,) = parse_spec("concept:fast/3@10")
    steer = c.resolve(tiny_model)
    proj = project_all(tiny_model.language_weights(), progress=False)
    expect = cluster(proj, "fast", k=3, layers=(0, n - 2))  # independent: the analysis API itself
    assert list(steer.neurons) == list(expect)  # concept search and the steer spell a neuron one way
    assert len(steer.neurons) == 3 and all(r.layer <= n - 2 for r in steer.neurons)
    assert steer.op == "clamp" and steer.alpha == 10
    assert resolve_spec(tiny_model, "concept:fast/3@10") == steer.format()
    # A layer range restricts the search; op=add carries over.
    (one,) = parse_spec("concept:fast/1/L1-1@2[op=add]")
    r = one.resolve(tiny_model)
    assert r.op == "add" and [x.layer for x in r.neurons] == [1]
    # Clamping the resolved concept writes sign·α at each of its neurons.
    ref = steer.neurons[0]
    out = cached_act(tiny_model, tiny_model.example_observation(), "concept:fast/3@10", name=ref.hook_name)
    assert torch.all(out[..., ref.index] == 10 * ref.sign)


def test_random_matched_to_a_concept_copies_its_pattern(tiny_model):
    concept = parse_spec("concept:fast/3@10")[0].resolve(tiny_model)
    listed = ",".join(f"L{r.layer}{'-' if r.sign < 0 else ''}" for r in concept.neurons)
    for seed in range(3):
        matched = parse_spec(f"random:~fast/3@10#{seed}")[0].resolve(tiny_model)
        assert matched == parse_spec(f"random:{listed}@10#{seed}")[0].resolve(tiny_model)
        assert [(r.layer, r.sign) for r in matched.neurons] == [(r.layer, r.sign) for r in concept.neurons]
