"""LlamaVLA specifics: OpenVLA's action bins, the checkpoint dir round trip, left-padded batches."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from core.models.llama_vla import ActionBins, LlamaVLA, tiny_llama_vla


def test_bins_decode_as_openvla():
    """OpenVLA, vocab 32000: token 31999 is the lowest bin, 31744 (= 32000 - 256) clips to the top one."""
    b = ActionBins.uniform(32000, scale=1.0)
    lo, hi = b.token_range
    assert (lo, hi) == (31744, 32000)
    assert b.normalized(31999) == pytest.approx(-1 + 1 / 255)
    assert b.normalized(31744) == b.normalized(31745) == pytest.approx(1 - 1 / 255)
    a = np.linspace(-1, 1, 41)
    assert np.abs(b.normalized(b.tokens(a)) - a).max() <= 1 / 255 + 1e-12  # within half a bin width
    assert ((b.tokens(a) >= lo) & (b.tokens(a) < hi)).all()


def test_unnormalise_with_stats_and_mask():
    b = ActionBins(1000, low=(0.0, -2.0), high=(1.0, 2.0), mask=(True, False))
    t = b.tokens([[1.0, 0.5]])  # the top bin; the unmasked dimension stays normalised
    out = b.decode(t)
    assert out.dtype == np.float64 and out.shape == (1, 2)
    assert out[0, 0] == pytest.approx(1 - 1 / 510) and out[0, 1] == pytest.approx(b.normalized(t)[0, 1])
    libero = ActionBins(1000, low=(0.0,), high=(1.0,), mask=(True,), gripper="openvla_libero")
    # dataset gripper 1 = open, 0 = closed; LIBERO wants -1 open, +1 close
    assert libero.decode(libero.tokens([[1.0], [-1.0]]))[:, 0].tolist() == [-1.0, 1.0]
    assert ActionBins.from_json(json.loads(json.dumps(b.to_json()))) == b
    with pytest.raises(ValueError, match="one entry per dimension"):
        ActionBins(1000, low=(0.0,), high=(1.0, 2.0), mask=(True,))
    with pytest.raises(ValueError, match="gripper='flip'"):
        ActionBins.uniform(1000, gripper="flip")


def test_checkpoint_dir_round_trip(tiny_llama_vla_dir, tiny_llama_vla_model):
    fresh = tiny_llama_vla(hidden=64, layers=4)  # the same seed as the saved one
    loaded = tiny_llama_vla_model
    assert isinstance(loaded, LlamaVLA) and loaded.bins == fresh.bins and loaded.prompt == fresh.prompt
    meta = json.loads((tiny_llama_vla_dir / "llama_vla.json").read_text())
    assert meta["action_bins"]["n_bins"] == 256 and meta["image_size"] == 32
    for k, v in fresh.lm.state_dict().items():
        assert torch.equal(v, loaded.lm.state_dict()[k]), k
    obs = fresh.example_observation("put the bowl on the plate")
    assert np.array_equal(fresh.select_action(obs), loaded.select_action(obs))


def test_actions_are_decoded_action_tokens(tiny_llama_vla_model):
    m = tiny_llama_vla_model
    batch = m.prepare(m.example_observation())
    ids, _ = m._decode(batch)
    lo, hi = m.bins.token_range
    assert ids.shape == (1, 7) and ((ids >= lo) & (ids < hi)).all()
    assert np.array_equal(m.select_action(m.example_observation()), m.bins.decode(ids.numpy())[0])
    m.reset_counts()
    with m.hooks([("vlm.L0.resid_pre", lambda a, c: None)]):
        m.select_action(m.example_observation())
    assert m.fired() == {"vlm.L0.resid_pre": 7}  # the prefix pass, then one pass per further action token


def test_left_padded_batch_matches_single_rows(tiny_llama_vla_model):
    """Rows of different prompt lengths in one batch read the same residuals as one at a time."""
    m = tiny_llama_vla_model
    obs = [m.example_observation("go", seed=1), m.example_observation("pick up the alphabet soup", seed=2)]
    batch = {"task": [o["task"] for o in obs], m.camera: torch.stack([o[m.camera] for o in obs])}
    with m.run_with_cache(["vlm.L2.resid_post"]) as both:
        m.run_prefix(batch)
    x = both["vlm.L2.resid_post"][0]
    for i, o in enumerate(obs):
        with m.run_with_cache(["vlm.L2.resid_post"]) as one:
            m.run_prefix(o)
        torch.testing.assert_close(x[i, -1], one["vlm.L2.resid_post"][0][0, -1], atol=1e-5, rtol=1e-4)
    assert m.predict_chunk(batch).shape == (2, 1, 7)


def test_the_surrogate_is_decode_on_a_peaked_softmax():
    """action_chunk's expected bin centre equals the argmax decode when all mass sits on one token."""
    bins = ActionBins.uniform(512, scale=0.5)
    lo, hi = bins.token_range
    ids = np.array([[lo, lo + 1, 300, 400, hi - 2, hi - 1, 333]])
    centres = torch.tensor(bins.normalized(np.arange(lo, hi)))
    onehot = torch.nn.functional.one_hot(torch.tensor(ids - lo), hi - lo).double()
    np.testing.assert_allclose(bins.decode_expected(onehot @ centres).numpy(), bins.decode(ids), atol=1e-12)
