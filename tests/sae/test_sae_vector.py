import torch

from core.sae.intervene import sae_hooks
from core.sae.vector import load_vector, save_vector, steering_vector
from core.steering.spec import parse_spec


def _planted(n=40, d=64, seed=0):
    """Pairs with planted latents: F3 only in x+ (target), F4 only in x- (anti-target), F5 in both with
    a difference (shared), F6 rare (2 pairs), rest noise in both."""
    g = torch.Generator().manual_seed(seed)
    zp = torch.zeros(n, d)
    zn = torch.zeros(n, d)
    zp[:, 3] = 2.0 + torch.rand(n, generator=g)
    zn[:, 4] = 1.5
    zp[:, 5], zn[:, 5] = 3.0, 1.0
    zp[:2, 6] = 9.0
    noise = torch.rand(n, d, generator=g) < 0.3
    zp[:, 10:] += noise[:, 10:] * 0.5
    zn[:, 10:] += noise[:, 10:] * 0.5  # same noise on both sides: zero delta
    return zp, zn


def test_filters_on_planted_latents():
    zp, zn = _planted()
    vec = steering_vector(zp, zn, min_freq=0.05, max_both=0.5, layer=1)
    assert vec.v[3] > 2 and abs(vec.v[4] + 1.5) < 1e-6
    assert vec.v[5] == 0 and vec.v[6] == 0  # shared and rare dropped
    assert vec.top(2) == [3, 4]
    reasons = {r["feature"]: r["reason"] for r in vec.table}
    assert reasons[5] == "shared" and reasons[6] == "rare"
    assert vec.meta["pairs"] == 40 and vec.meta["n_kept"] >= 2


def test_thresholds_are_parameters():
    zp, zn = _planted()
    loose = steering_vector(zp, zn, min_freq=0.0, max_both=1.0)
    assert loose.v[5] == 2.0 and loose.v[6] > 0


def test_vector_save_resolve_apply(tmp_path, tiny_llama, tiny_sae_dir):
    zp, zn = _planted(d=128)
    vec = steering_vector(zp, zn, layer=1, sae=str(tiny_sae_dir), axis="open_close")
    path = save_vector(vec, tmp_path / "oc.safetensors")
    back = load_vector(str(path))
    assert torch.equal(back.v, vec.v) and back.layer == 1 and back.meta["axis"] == "open_close"
    assert back.table[0]["feature"] == 3
    (steer,) = parse_spec(f"sae:L1:v={path}@2[sae={tiny_sae_dir}]")
    ((hook, edit),) = sae_hooks(tiny_llama, steer)
    x = torch.randn(1, 4, 64)
    assert torch.allclose(edit(x) - x, (2 * vec.v) @ edit.sae.W_dec, atol=1e-4)


def test_random_vector_is_matched_and_seeded(tmp_path, tiny_llama, tiny_sae_dir):
    """random-vector: same values on other features, same decoded push size, a new direction per draw."""
    from core.sae.vector import matched_random_vector
    from core.steering.spec import format_spec

    zp, zn = _planted(d=128)
    path = save_vector(steering_vector(zp, zn, layer=1, sae=str(tiny_sae_dir)), tmp_path / "oc.safetensors")
    v = load_vector(str(path)).v
    spec = f"random-vector:L1:~{path}@2#3[sae={tiny_sae_dir}]"
    (steer,) = parse_spec(spec)
    assert format_spec([steer]) == spec and steer.drawable and steer.with_draw(5).seed == 5
    assert steer.files()["vector"] == [path]
    ((hook, edit),) = steer.hooks(tiny_llama)
    W = edit.sae.W_dec.float()
    r = edit.vector.float()
    support, rsupport = set(torch.nonzero(v).flatten().tolist()), set(torch.nonzero(r).flatten().tolist())
    assert len(rsupport) == len(support) and not rsupport & support
    assert torch.isclose((r @ W).norm(), (v @ W).norm(), rtol=1e-4)
    # Same values up to the one norm-matching scale.
    scale = (v @ W).norm() / (matched_random_vector(v, torch.eye(128), 3) @ W).norm()
    assert torch.allclose(torch.sort(r[r != 0] / scale).values, torch.sort(v[v != 0]).values, atol=1e-5)
    x = torch.randn(1, 4, 64)
    assert torch.allclose(edit(x) - x, (2 * r) @ W, atol=1e-4)  # applied exactly as sae:…:v= applies v
    assert torch.equal(steer.hooks(tiny_llama)[0][1].vector, edit.vector)  # seeded: the same draw again
    other = steer.with_draw(4).hooks(tiny_llama)[0][1].vector
    assert not torch.equal(other, edit.vector)


def test_random_features_control_matches_a_feature_steer(tiny_llama, tiny_sae_dir):
    """random-vector:…:~F3,F5 — the control for sae:…:F3,F5@α: two other features, the decoded edit as
    long as α·(W_dec[3] + W_dec[5])."""
    from core.steering.spec import format_spec, matched_control

    spec = f"sae:L1:F3,F5@2[sae={tiny_sae_dir}]"
    ctrl = matched_control(spec, 4)
    assert ctrl == f"random-vector:L1:~F3,F5@2#4[sae={tiny_sae_dir}]" and format_spec(parse_spec(ctrl)) == ctrl
    ((_, edit),) = parse_spec(ctrl)[0].hooks(tiny_llama)
    W = edit.sae.W_dec.float()
    r = edit.vector.float()
    assert set(torch.nonzero(r).flatten().tolist()).isdisjoint({3, 5}) and int((r != 0).sum()) == 2
    assert torch.isclose((r @ W).norm(), (W[3] + W[5]).norm(), rtol=1e-4)
    import pytest

    with pytest.raises(IndexError, match="out of range"):
        parse_spec(f"random-vector:L1:~F999@2#0[sae={tiny_sae_dir}]")[0].hooks(tiny_llama)
