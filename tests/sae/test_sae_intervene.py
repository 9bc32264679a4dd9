import numpy as np
import pytest
import torch

from core.sae.intervene import SaeEdit, sae_hooks
from core.steering.spec import parse_spec


def _actions(model, hooks, obs):
    model.reset()
    with model.hooks(hooks):
        return model.select_action(obs)


def test_alpha_zero_bit_identical_tiny(tiny_llama, tiny_sae_dir):
    obs = tiny_llama.example_observation("open the gripper and put the bowl on the plate")
    base = _actions(tiny_llama, [], obs)
    (s0,) = parse_spec(f"sae:L1:F3,F9@0[sae={tiny_sae_dir}]")
    assert np.array_equal(_actions(tiny_llama, sae_hooks(tiny_llama, s0), obs), base)
    # and the residual itself is bit-identical, not just the argmax'd actions
    with tiny_llama.run_with_cache(["vlm.L2.resid_pre"]) as c0:
        tiny_llama.run_prefix(obs)
    with tiny_llama.hooks(sae_hooks(tiny_llama, s0)), tiny_llama.run_with_cache(["vlm.L2.resid_pre"]) as c1:
        tiny_llama.run_prefix(obs)
    assert torch.equal(c0["vlm.L2.resid_pre"][0], c1["vlm.L2.resid_pre"][0])


def test_edit_changes_residual_by_decoded_latents(tiny_llama, tiny_sae_dir):
    (steer,) = parse_spec(f"sae:L1:F5@3[sae={tiny_sae_dir}]")
    ((hook, edit),) = sae_hooks(tiny_llama, steer)
    x = torch.randn(1, 6, 64)
    out = edit(x)
    w = edit.sae.W_dec[5]
    assert torch.allclose(out - x, 3 * w.expand_as(x), atol=1e-5)
    last = SaeEdit(edit.sae, 3.0, features=(5,), pos="last")(x)
    assert torch.equal(last[:, :-1], x[:, :-1]) and not torch.equal(last[:, -1], x[:, -1])
    z5 = edit.sae.encode(x)[..., 5:6]
    setz = SaeEdit(edit.sae, 0.0, features=(5,), mode="set")(x)  # set to 0: feature 5's decoded part removed
    assert torch.allclose(setz - x, -z5 * w, atol=1e-5)
    drop = SaeEdit(edit.sae, 0.0, features=(5,), keep_error=False)(x)
    assert torch.allclose(drop, edit.sae.decode(edit.sae.encode(x)), atol=1e-6)


def _alpha_zero_then_steer(model, tmp_path, layer):
    from saetest_helpers import make_sae

    make_sae(model.info.d_model, d_sae=256, hook_name=f"vlm.L{layer}.resid_post").save_model(tmp_path / "s")
    obs = model.example_observation("open the gripper")
    noise = torch.randn(1, model.info.chunk_size, model.policy.config.max_action_dim,
                        generator=torch.Generator().manual_seed(0))

    def act(spec):
        model.reset()
        with model.hooks(sae_hooks(model, parse_spec(spec)[0]) if spec else []):
            return model.select_action(obs, noise=noise)

    base = act("")
    assert np.array_equal(base, act(f"sae:L{layer}:F1,F2@0[sae={tmp_path / 's'}]"))
    assert np.array_equal(base, act(f"sae:L{layer}:F1,F2@0[pos=last,sae={tmp_path / 's'}]"))
    assert not np.array_equal(base, act(f"sae:L{layer}:F1,F2@50[sae={tmp_path / 's'}]"))


def test_alpha_zero_bit_identical_tiny_smolvla(tiny_model, tmp_path):
    """A small SmolVLA of the real LeRobot architecture (shared fixture from tests/conftest.py)."""
    _alpha_zero_then_steer(tiny_model, tmp_path, layer=1)


@pytest.mark.slow  # ~20 s idle, minutes on a loaded machine; the tiny SmolVLA test above runs by default
def test_alpha_zero_bit_identical_embedded_smolvla(embedded_model, tmp_path):
    """The embedded SmolVLA-135 (real SmolLM2 weights), with an SAE of its width at layer 16."""
    _alpha_zero_then_steer(embedded_model, tmp_path, layer=16)
