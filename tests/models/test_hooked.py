"""Hook points of the real SmolVLA classes: where they fire, what edits do, and that they clean up."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest
import torch

from core.steering import apply_steers


def act(model, obs, seed=0):
    model.reset()
    torch.manual_seed(seed)  # the flow-matching noise
    return model.select_action(obs)


def test_tiny_checkpoint_dir_loads_and_acts(tiny_model):
    """A save_pretrained dir (the layout of a hub checkpoint), loaded from disk: no hub download is tried."""
    assert tiny_model.info.n_vlm_layers == 4 and tiny_model.info.d_model == 64
    a = act(tiny_model, tiny_model.example_observation())
    assert a.shape == (7,) and np.isfinite(a).all()


def test_loading_leaves_stdout_to_results(tiny_smolvla_dir, capsys):
    """LeRobot's construction notes go to stderr: `--json` commands print only their JSON."""
    from core.models import load_model

    load_model(str(tiny_smolvla_dir), device="cpu")
    out = capsys.readouterr()
    assert out.out == "" and "VLM layers" in out.err


def test_hook_points_fire_where_documented(tiny_model):
    m = tiny_model
    names = m.hook_names()
    assert "vlm.L0.resid_pre" in names and "expert.L3.mlp.act" in names and len(names) == 2 * 4 * 3
    with m.run_with_cache(names) as cache:
        act(m, m.example_observation())
    steps = m.policy.config.num_steps
    for name in names:
        expected = 1 if name.startswith("vlm.") else steps  # prefix once per chunk; expert per denoising step
        assert len(cache[name]) == expected, name
    T = cache["vlm.L0.resid_pre"][0].shape[1]
    assert cache["vlm.L1.mlp.act"][0].shape == (1, T, 128)
    assert cache["expert.L1.mlp.act"][0].shape[1] == m.info.chunk_size
    # resid_post of layer l is resid_pre of layer l+1
    torch.testing.assert_close(cache["vlm.L1.resid_post"][0], cache["vlm.L2.resid_pre"][0])
    assert m._hooks == {}


def test_empty_and_zero_add_are_bit_identical(tiny_model):
    m = tiny_model
    obs = m.example_observation()
    base = act(m, obs)
    with m.hooks([]):
        assert np.array_equal(act(m, obs), base)
    with apply_steers(m, "add:L1:5,L2:7,expert.L0:3@0"):
        assert np.array_equal(act(m, obs), base)
    with m.hooks([("vlm.L1.resid_post", lambda a, c: a.clone()), ("vlm.L0.resid_pre", lambda a, c: a.clone())]):
        assert np.array_equal(act(m, obs), base)


def test_clamp_on_real_neurons_changes_actions(embedded_model):
    m = embedded_model
    obs = m.example_observation("pick up the alphabet soup and place it in the basket")
    base = act(m, obs)
    with apply_steers(m, "clamp:L25:1187,L27:188,L24:108@10"):
        steered = act(m, obs)
    assert np.abs(steered - base).max() > 1e-4
    assert np.array_equal(act(m, obs), base)  # and nothing is left behind


def test_clamp_sets_exactly_the_chosen_neurons(tiny_model):
    m = tiny_model
    obs = m.example_observation()
    with m.run_with_cache(["vlm.L1.mlp.act"]) as before:
        act(m, obs)
    with apply_steers(m, "clamp:L1:5,L1:9@3.5"):
        with m.run_with_cache(["vlm.L1.mlp.act"]) as after:
            act(m, obs)
    b, a = before["vlm.L1.mlp.act"][0], after["vlm.L1.mlp.act"][0]
    assert torch.all(a[..., [5, 9]] == 3.5)
    others = [i for i in range(b.shape[-1]) if i not in (5, 9)]
    assert torch.equal(a[..., others], b[..., others])


def test_hooks_removed_on_exception(tiny_model):
    m = tiny_model
    with pytest.raises(RuntimeError, match="boom"):
        with m.hooks([("vlm.L1.mlp.act", lambda a, c: a * 0)]):
            raise RuntimeError("boom")
    assert m._hooks == {}
    with pytest.raises(ZeroDivisionError):
        with m.hooks([("vlm.L1.mlp.act", lambda a, c: 1 / 0)]):
            act(m, m.example_observation())
    assert m._hooks == {}


@pytest.mark.parametrize("spec, message", [
    ("clamp:L4:1@5", r"vlm layer 4 out of range: valid layers are 0\.\.3"),
    ("clamp:L1:128@5", r"neuron 128 of vlm layer 1 out of range: valid indices are 0\.\.127"),
    ("clamp:expert.L9:1@5", r"expert layer 9 out of range: valid layers are 0\.\.3"),
    ("random:L7@5#0", r"vlm layer 7 out of range"),
])
def test_out_of_range_fails_loudly(tiny_model, spec, message):
    with pytest.raises(IndexError, match=message):
        with apply_steers(tiny_model, spec):
            pass
    assert tiny_model._hooks == {}


def test_bad_hook_name_and_inert_layer_warning(tiny_model):
    with pytest.raises(ValueError, match="hook point 'vlm.L1.attn'"):
        with tiny_model.hooks([("vlm.L1.attn", lambda a, c: None)]):
            pass
    with pytest.warns(UserWarning, match="last VLM layer"):
        with apply_steers(tiny_model, "clamp:L3:1@5"):
            pass


def test_embedded_language_backbone_is_real_smollm2(embedded_model):
    """The VLM text model carries SmolLM2-135M's weights: greedy decoding knows Paris."""
    wx = embedded_model.policy.model.vlm_with_expert
    tok = wx.processor.tokenizer
    text = wx.get_vlm_model().text_model
    ids = tok("The capital of France is", return_tensors="pt").input_ids
    with torch.no_grad():
        for _ in range(2):
            h = text(input_ids=ids).last_hidden_state
            nxt = wx.vlm.lm_head(h[:, -1]).argmax(-1, keepdim=True)
            ids = torch.cat([ids, nxt], 1)
    assert tok.decode(ids[0, -2:]).startswith(" Paris")


def test_language_weights_match_the_modules(embedded_model):
    w = embedded_model.language_weights()
    assert w.n_layers == 30 and w.d_mlp == 1536 and w.unembed.shape[1] == 576
    assert w.down_proj[25].shape == (576, 1536)


def test_cached_rope_is_lerobots_bit_for_bit():
    from core.models.smolvla.reuse import lerobot_rope, cached_rope

    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, 7, 3, 64, generator=g)
    for positions in (torch.arange(7).expand(2, 7), torch.tensor([[0, 1, 2, 2, 3, 4, 5], [3, 4, 5, 6, 7, 8, 9]])):
        for _ in range(2):  # computed, then from the cache
            assert torch.equal(cached_rope(x, positions), lerobot_rope(x, positions))
    assert not torch.equal(cached_rope(x, positions + 1), lerobot_rope(x, positions))


def test_prefix_projections_are_computed_once_per_chunk(tiny_model):
    """The expert's K/V projections of the prefix cache: one tensor for all denoising steps of a chunk, a
    new one for the next chunk."""
    m = tiny_model
    wx = m.policy.model.vlm_with_expert
    proj = wx.lm_expert.layers[1].self_attn.k_proj  # layer 1: cross-attention (self-attention every 2nd)
    outputs = []
    handle = proj.register_forward_hook(lambda mod, args, out: outputs.append(out))
    try:
        m.predict_chunk(m.example_observation())
        m.predict_chunk(m.example_observation())
    finally:
        handle.remove()
    steps = m.policy.config.num_steps
    assert len(outputs) == 2 * steps
    assert all(o is outputs[0] for o in outputs[:steps]) and outputs[steps] is not outputs[0]
    assert "forward" not in vars(wx.lm_expert.layers[0].self_attn.k_proj)  # self-attention: nothing to reuse


def test_the_fast_passes_are_lerobots_to_float_rounding_and_hooks_see_the_same(tiny_model):
    from core.models.smolvla.denoise import lerobot_path

    m = tiny_model
    wx = m.policy.model.vlm_with_expert
    obs = m.example_observation()
    names = m.hook_names()
    runs = []
    for reference in (False, True):
        with lerobot_path(wx) if reference else contextlib.nullcontext(), m.run_with_cache(names) as cache:
            torch.manual_seed(0)
            runs.append((m.predict_chunk(obs), cache))
    (ours, ours_cache), (theirs, theirs_cache) = runs
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-5)
    for name in names:
        fires = m.policy.config.num_steps if name.startswith("expert.") else 1
        assert len(ours_cache[name]) == len(theirs_cache[name]) == fires, name
        torch.testing.assert_close(ours_cache[name][-1], theirs_cache[name][-1], rtol=1e-4, atol=1e-4)
    assert "forward" in vars(wx)  # the block put the fast path back
    torch.manual_seed(0)
    assert np.array_equal(m.predict_chunk(obs), ours)  # and it is bit-identical to itself
    for spec in ("add:expert.L1:3@2", "add:L1:5@3"):  # a steer of each pass acts on the fast path as on LeRobot's
        with apply_steers(m, spec):
            torch.manual_seed(0)
            steered = m.predict_chunk(obs)
            with lerobot_path(wx):
                torch.manual_seed(0)
                np.testing.assert_allclose(m.predict_chunk(obs), steered, rtol=0, atol=1e-5)
        assert np.abs(steered - ours).max() > 1e-4, spec
    m.action_attention(obs)
    assert "forward" in vars(wx) and "eager_attention_forward" not in vars(wx)
