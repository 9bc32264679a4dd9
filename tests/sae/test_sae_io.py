import math

import pytest
import torch

from core.sae.intervene import sae_hooks
from core.sae.saes import load_sae, save_sae
from core.steering.spec import SaeSteer, parse_spec
from saetest_helpers import make_sae


def test_save_load_round_trip(tmp_path):
    sae = make_sae(64)
    save_sae(sae, tmp_path / "a", model_name="tiny")
    back = load_sae(str(tmp_path / "a"))
    assert (tmp_path / "a" / "cfg.json").exists() and (tmp_path / "a" / "sae_weights.safetensors").exists()
    for name, p in sae.state_dict().items():
        assert torch.equal(p, back.state_dict()[name]), name
    x = torch.randn(5, 64)
    assert torch.equal(sae.encode(x), back.encode(x))
    assert back.cfg.metadata.hook_name == "vlm.L1.resid_post" and back.cfg.metadata.model_name == "tiny"


def test_fp16_save_halves_file(tmp_path):
    save_sae(make_sae(64), tmp_path / "f32")
    save_sae(make_sae(64), tmp_path / "f16", dtype="float16")
    s32 = (tmp_path / "f32" / "sae_weights.safetensors").stat().st_size
    s16 = (tmp_path / "f16" / "sae_weights.safetensors").stat().st_size
    assert s16 < 0.6 * s32
    assert load_sae(str(tmp_path / "f16")).W_dec.dtype == torch.float16


def test_width_mismatch_names_both(tmp_path, tiny_llama):
    make_sae(32).save_model(tmp_path / "narrow")
    steer = SaeSteer(layer=1, alpha=2.0, features=(3,), sae=str(tmp_path / "narrow"))
    with pytest.raises(ValueError, match=r"d_in=32.*d_model=64"):
        sae_hooks(tiny_llama, steer)


def test_bad_layer_feature_alpha(tiny_sae_dir, tiny_llama):
    with pytest.raises(IndexError, match=r"0\.\.3"):
        sae_hooks(tiny_llama, SaeSteer(layer=9, alpha=1.0, features=(1,), sae=str(tiny_sae_dir)))
    with pytest.raises(IndexError, match=r"0\.\.127"):
        sae_hooks(tiny_llama, SaeSteer(layer=1, alpha=1.0, features=(500,), sae=str(tiny_sae_dir)))
    with pytest.raises(ValueError, match="finite"):
        sae_hooks(tiny_llama, SaeSteer(layer=1, alpha=math.inf, features=(1,), sae=str(tiny_sae_dir)))
    with pytest.raises(FileNotFoundError, match="no SAE for layer 2"):
        sae_hooks(tiny_llama, SaeSteer(layer=2, alpha=1.0, features=(1,)))


def test_spec_string_resolves(tiny_sae_dir, tiny_llama):
    (steer,) = parse_spec(f"sae:L1:F3,F7@4[pos=last,sae={tiny_sae_dir}]")
    ((hook, fn),) = sae_hooks(tiny_llama, steer)
    assert hook == "vlm.L1.resid_post" and fn.pos == "last" and fn.features.tolist() == [3, 7]


def test_sae_lens_llama_hook_name_attaches(tmp_path, tiny_llama):
    """A LLaMA SAE from SAE Lens records blocks.{l}.hook_resid_pre: it attaches at vlm.L{l}.resid_pre."""
    make_sae(64, hook_name="blocks.2.hook_resid_pre").save_model(tmp_path / "lens")
    ((hook, fn),) = sae_hooks(tiny_llama, SaeSteer(layer=2, alpha=1.0, features=(0,), sae=str(tmp_path / "lens")))
    assert hook == "vlm.L2.resid_pre"
    obs = tiny_llama.example_observation()
    base = tiny_llama.select_action(obs)
    with tiny_llama.hooks([(hook, SaeEdit_big(fn))]):
        assert not (tiny_llama.select_action(obs) == base).all()


def SaeEdit_big(fn):
    from core.sae.intervene import SaeEdit

    return SaeEdit(fn.sae, 200.0, features=(0, 1, 2))


def test_a_user_trained_sae_never_shadows_the_shipped_default(tmp_path, monkeypatch):
    """`vlalens sae train --layer 16` without --out lands in the cache; even under the shipped SAE's own
    name it must not replace the default for layer 16 (every README figure was measured with that one)."""
    import shutil

    from core.sae.saes import ASSETS, DEFAULT_SAE, resolve_sae_dir, user_dir

    monkeypatch.setenv("VLALENS_CACHE", str(tmp_path))
    shutil.copytree(ASSETS / DEFAULT_SAE, user_dir() / DEFAULT_SAE)  # same name, same hook point, in the cache
    assert resolve_sae_dir(None, layer=16) == ASSETS / DEFAULT_SAE
    assert resolve_sae_dir(DEFAULT_SAE) == ASSETS / DEFAULT_SAE
    assert resolve_sae_dir(str(user_dir() / DEFAULT_SAE)) == user_dir() / DEFAULT_SAE  # an explicit dir wins
