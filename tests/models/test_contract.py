"""The model contract (core.models.hooks.VLAModel), one set of checks for every adapter: the tiny SmolVLA
(HookedVLA, LeRobot's real classes) and a tiny random LlamaVLA saved and reloaded as a checkpoint dir."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import torch

from core.models.hooks import KINDS, RolloutStopped, VLAModel, hook_name, parse_hook_name
from core.sae.intervene import sae_hooks
from core.steering import apply_steers
from core.steering.spec import parse_spec
from modeltest_helpers import small_sae

STEPS = 16


@pytest.fixture(params=["smolvla", "llama_vla"])
def model(request):
    return request.getfixturevalue("tiny_model" if request.param == "smolvla" else "tiny_llama_vla_model")


@pytest.fixture(scope="module")
def sim():
    """One 32 px agentview LIBERO sim for both models (each resizes the image it reads)."""
    from core.sim.libero import LiberoSim

    s = LiberoSim("libero_object", 0, 0, seed=0, image_size=32, cameras=("image",))
    yield s
    s.close()


def torch_hooks(model) -> int:
    """Torch hooks on the model's layers: a point's are attached only while it has a named hook."""
    return sum(len(m._forward_pre_hooks) + len(m._forward_hooks)
               for layers in model._layers.values() for layer in layers for m in layer.modules())


def act(model, obs, **kw):
    model.reset()
    torch.manual_seed(0)  # SmolVLA's flow-matching noise; LlamaVLA decodes greedily
    return model.select_action(obs, **kw)


def test_implements_the_protocol(model):
    assert isinstance(model, VLAModel)
    info = model.info
    assert info.n_vlm_layers == 4 and info.action_dim == 7 and info.d_model == 64
    assert isinstance(model.device, str) and isinstance(model.state_keys, list)
    w = model.language_weights()
    assert w.n_layers == info.n_vlm_layers and w.d_mlp == info.d_mlp
    assert w.down_proj[0].shape == (info.d_model, info.d_mlp) and w.unembed.shape[1] == info.d_model
    assert isinstance(w.tokenizer.decode([65]), str)


def test_hook_names_and_range_checks(model):
    names = model.hook_names()
    n_expert = model.info.n_expert_layers
    assert len(names) == len(set(names)) == len(KINDS) * (model.info.n_vlm_layers + n_expert)
    for name in names:
        module, layer, kind = parse_hook_name(name)
        assert hook_name(module, layer, kind) == name and model.check_hook(name, editing=False) == (module, layer, kind)
    assert "vlm.L0.resid_pre" in names and "vlm.L3.mlp.act" in names
    assert ("expert.L0.mlp.act" in names) == (n_expert > 0)
    with pytest.raises(IndexError, match=r"vlm layer 4 out of range: valid layers are 0\.\.3"):
        model.check_layer("vlm", 4)
    with pytest.raises(IndexError, match=rf"valid indices are 0\.\.{model.info.d_mlp - 1}"):
        model.check_neuron("vlm", 1, model.info.d_mlp)
    with pytest.raises(ValueError, match="hook point 'vlm.L1.attn'"):
        model.check_hook("vlm.L1.attn")


def test_hooks_fire_are_counted_and_cached(model):
    obs = model.example_observation()
    vlm = [n for n in model.hook_names() if n.startswith("vlm.")]
    model.reset_counts()
    with model.run_with_cache(vlm) as cache:
        act(model, obs)
    fired = model.fired()
    assert fired == {n: len(cache[n]) for n in vlm} and min(fired.values()) >= 1
    first = cache["vlm.L1.resid_post"][0]
    assert first.ndim == 3 and first.shape[-1] == model.info.d_model
    assert cache["vlm.L1.mlp.act"][0].shape[-1] == model.info.d_mlp
    torch.testing.assert_close(cache["vlm.L1.resid_post"][0], cache["vlm.L2.resid_pre"][0])
    model.reset_counts()
    with model.run_with_cache(vlm) as prefix:
        model.run_prefix(obs)
    assert all(len(prefix[n]) == 1 for n in vlm) and model.fired() == {n: 1 for n in vlm}
    assert model._hooks == {}


def test_hooks_are_removed_on_error(model):
    obs = model.example_observation()
    base = act(model, obs)
    with pytest.raises(ZeroDivisionError):
        with model.hooks([("vlm.L1.mlp.act", lambda a, c: 1 / 0)]):
            act(model, obs)
    with pytest.raises(RuntimeError, match="boom"):
        with model.hooks([("vlm.L2.resid_post", lambda a, c: a * 0)]):
            raise RuntimeError("boom")
    assert model._hooks == {} and torch_hooks(model) == 0
    assert np.array_equal(act(model, obs), base)


def test_torch_hooks_live_only_while_a_point_is_hooked(model):
    assert torch_hooks(model) == 0
    keep = lambda a, c: None  # noqa: E731
    with model.hooks([("vlm.L1.resid_post", keep), ("vlm.L1.mlp.act", keep)]):
        attached = torch_hooks(model)
        with model.hooks([("vlm.L1.mlp.act", keep), ("vlm.L0.resid_pre", keep)]):
            assert torch_hooks(model) == attached + 1  # a second fn on a hooked point adds no torch hook
        assert torch_hooks(model) == attached  # the outer block's points are still read
        model.reset_counts()
        act(model, model.example_observation())
        fired = model.fired()  # once per VLM pass (LlamaVLA: one per action token)
        assert set(fired) == {"vlm.L1.resid_post", "vlm.L1.mlp.act"} and len(set(fired.values())) == 1
    assert torch_hooks(model) == 0


def test_clamp_changes_the_action_and_leaves_nothing_behind(model):
    obs = model.example_observation()
    base = act(model, obs)
    assert base.shape == (7,) and base.dtype == np.float64 and np.isfinite(base).all()
    with apply_steers(model, "clamp:L1:5,L1:9,L2:3@50"):
        steered = act(model, obs)
    assert not np.array_equal(steered, base)
    with apply_steers(model, "add:L1:5,L1:9@0"):
        assert np.array_equal(act(model, obs), base)
    assert np.array_equal(act(model, obs), base)


def test_sae_steer_changes_the_action_and_alpha_zero_is_bit_identical(model, tmp_path):
    hook = "vlm.L1.resid_post"
    small_sae(model.info.d_model, hook).save_model(tmp_path / "sae")
    obs = model.example_observation("open the gripper")

    def steered(spec):
        with model.hooks(sae_hooks(model, parse_spec(spec)[0])):
            return act(model, obs)

    base = act(model, obs)
    assert np.array_equal(steered(f"sae:L1:F1,F2,F3@0[sae={tmp_path / 'sae'}]"), base)
    assert np.array_equal(steered(f"sae:L1:F1,F2,F3@0[pos=last,sae={tmp_path / 'sae'}]"), base)
    assert not np.array_equal(steered(f"sae:L1:F1,F2,F3@100[sae={tmp_path / 'sae'}]"), base)


def test_chunking_and_interruptible(model):
    obs = model.example_observation()
    model.reset()
    assert model.needs_new_chunk()
    for _ in range(model.info.n_action_steps):
        model.select_action(obs)
    assert model.needs_new_chunk()  # the queue is empty again after one chunk's actions
    assert model.predict_chunk(obs).shape == (model.info.chunk_size, 7)
    stop = threading.Event()
    stop.set()
    model.reset()
    with model.interruptible(stop), pytest.raises(RolloutStopped):
        model.select_action(obs)
    assert torch_hooks(model) == 0
    with model.interruptible(None):  # what a rollout without a stop button passes: no checks on its passes
        assert torch_hooks(model) == 0
    assert np.isfinite(act(model, obs)).all()  # outside the block nothing stops it


def test_a_16_step_libero_rollout(model, sim):
    from core.experiments.rollout import run_rollout

    r = run_rollout(model, sim, "add:L1:3@0", steps=STEPS, seed=3, init=0, record_poses=False)
    s = r.steps
    assert len(s) == STEPS and np.isfinite(s[[f"action_{i}" for i in range(7)]].to_numpy()).all()
    n = model.info.n_action_steps
    assert s["chunk_start"].tolist() == [k % n == 0 for k in range(STEPS)]
    assert r.fired["vlm.L1.mlp.act"] == s["hooks_fired"].sum() >= STEPS // n  # a pass per chunk at least
    assert r.metrics["mean_disp"] > 0 and r.metrics["steps"] == STEPS


def test_action_chunk_is_differentiable_in_real_units(model):
    """What attribution differentiates: a [chunk, action_dim] tensor whose gradient reaches the VLM's
    activations; with SmolVLA the very values predict_chunk returns (one preparation path), with
    LlamaVLA the documented surrogate (expected bin centre) inside the action bins' range."""
    from core.models.hooks import chunk_noise

    obs = model.example_observation()
    noise = chunk_noise(model, 3)
    assert (noise is None) == (model.info.noise_shape is None)
    leaves = []

    def leaf(act, ctx):
        leaves.append(torch.zeros_like(act, requires_grad=True))
        assert ctx.pad_mask is not None and ctx.pad_mask.shape == act.shape[:2]  # the mask via the hook context
        return act + leaves[-1]

    with torch.enable_grad(), model.hooks([("vlm.L1.mlp.act", leaf)], editing=False):
        chunk = model.action_chunk(obs, noise)
        grads = torch.autograd.grad(chunk[:, :3].norm(dim=-1).mean(), leaves)
    assert chunk.shape == (model.info.chunk_size, 7) and sum(float(g.abs().sum()) for g in grads) > 0
    plain = model.predict_chunk(obs, noise=None if noise is None else noise.clone())
    if model.info.noise_shape is not None:
        assert np.array_equal(chunk.detach().numpy().astype(np.float64), plain)
    else:
        lo, hi = np.array(model.bins.low), np.array(model.bins.high)
        assert ((chunk.detach().numpy() >= lo - 1e-6) & (chunk.detach().numpy() <= hi + 1e-6)).all()


def test_whatif_and_attribute_run_on_the_adapter(model):
    """The dashboard's what-if preview and effect list reach the model through the contract only."""
    from core.analysis.attribution import attribute
    from core.experiments.whatif import preview

    obs = model.example_observation()
    w = preview(model, obs, np.zeros(3), "clamp:L1:5,L1:9,L2:3@50", control_draws=1)
    assert w.steered.shape == w.base.shape == (model.info.chunk_size, 7) and len(w.controls) == 1
    assert not np.array_equal(w.steered, w.base)
    assert np.array_equal(preview(model, obs, np.zeros(3), "add:L1:5@0").steered, w.base)  # same noise
    df = attribute(model, "speed", [obs], layers="1")
    assert len(df) == model.info.d_mlp and df["score"].max() > 0
    assert df.attrs["metric_pos"] != df.attrs["metric_neg"]


def test_cli_attribute_on_a_llama_vla_checkpoint_dir(tiny_llama_vla_dir, capsys):
    """`vlalens attribute` on a LlamaVLA dir, with the patching check (fires concatenated over the
    decoding passes). Its byte tokens split quickly/slowly unevenly, so speed reads fast/slow."""
    import json

    from core.cli import main

    code = main(["attribute", "--model", str(tiny_llama_vla_dir), "--metric", "speed", "--synthetic", "--frames", "2",
                 "--check", "4", "--check-frames", "1", "--top", "3", "--json"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0 and len(d["rows"]) == 3 and d["meta"]["contrast"] == ["fast {t}", "slow {t}"]
    assert d["check"]["n_neurons"] == 4 and all(np.isfinite(r["actual"]) for r in d["check"]["rows"])
