import numpy as np
import pytest
import torch

from core.analysis import vocab as V


def brute(weights, layer, index, k, final_norm):
    w = weights.down_proj[layer][:, index].float()
    u = weights.unembed.float() * (weights.final_norm.float() if final_norm else 1)
    logits = u @ w
    return logits.topk(k), logits.topk(k, largest=False)


@pytest.mark.parametrize("final_norm", [True, False])
def test_project_all_matches_direct_on_tiny(tiny_weights, tmp_path, final_norm):
    proj = V.project_all(tiny_weights, k=30, final_norm=final_norm, root=tmp_path, progress=False)
    assert proj.ids["pos"].shape == (3, 40, 30) and proj.final_norm is final_norm
    for layer in range(3):
        for index in range(40):
            (pv, pi), (nv, ni) = brute(tiny_weights, layer, index, 30, final_norm)
            np.testing.assert_array_equal(proj.ids["pos"][layer, index], pi.numpy())
            np.testing.assert_array_equal(proj.ids["neg"][layer, index], ni.numpy())
            np.testing.assert_allclose(proj.scores["pos"][layer, index], pv.numpy(), rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(proj.scores["neg"][layer, index], nv.numpy(), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("vocab", [20000, 20003])  # whole blocks only; a partial last block
def test_blocked_topk_exact_on_large_vocab(vocab):
    """The block-max path (several row tiles) against a plain topk, including a degenerate row (all
    scores equal) and exact ties (repeated unembedding rows): equal scores come lowest id first."""
    g = torch.Generator().manual_seed(0)
    a, u = torch.randn(50, 16, generator=g), torch.randn(vocab, 16, generator=g)
    u[vocab - 1], u[7000] = u[11], u[12000]  # ties, one of them in the last (partial) block
    a[3] = 0
    pv, pi, nv, ni = V.topk_rows(a, u, 40, rows=16, block=32)
    full = a @ u.T
    for vals, ids, largest in ((pv, pi, True), (nv, ni, False)):
        ref = full.topk(40, 1, largest=largest).values
        assert torch.equal(vals, ref)
        for r in range(len(a)):
            if r == 3:  # all tied: which 40 is arbitrary (as for a plain topk), but 40 distinct ones
                assert len(set(ids[r].tolist())) == 40
                continue
            order = sorted(range(vocab), key=lambda i: (-full[r, i].item() if largest else full[r, i].item(), i))
            assert ids[r].tolist() == order[:40]


def test_real_projection_matches_direct(real_weights, real_proj):
    assert real_proj.ids["pos"].shape == (30, 1536, 50)
    for layer, index in [(0, 0), (13, 700), (25, 1187), (29, 1535)]:
        direct = V.project_neuron(real_weights, layer, index, k=50)
        for sign in ("pos", "neg"):
            assert [t["id"] for t in direct[sign]] == real_proj.ids[sign][layer, index].tolist()
            np.testing.assert_allclose([t["score"] for t in direct[sign]], real_proj.scores[sign][layer, index],
                                       rtol=1e-4, atol=1e-4)
            top = real_proj.top(layer, index, sign, 5)
            assert [(t["id"], t["token"]) for t in top] == [(t["id"], t["token"]) for t in direct[sign][:5]]
        (pv, pi), _ = brute(real_weights, layer, index, 5, True)
        assert [t["id"] for t in direct["pos"][:5]] == pi.tolist()


def test_project_neuron_strings_and_order(real_weights):
    res = V.project_neuron(real_weights, 25, 1187, k=10, final_norm=False)
    assert set(res) == {"pos", "neg"} and len(res["pos"]) == 10
    assert all(set(t) == {"token", "id", "score"} for t in res["pos"] + res["neg"])
    assert [t["score"] for t in res["pos"]] == sorted((t["score"] for t in res["pos"]), reverse=True)
    assert [t["score"] for t in res["neg"]] == sorted(t["score"] for t in res["neg"])
    assert res["pos"][0]["score"] > 0 > res["neg"][0]["score"]
    assert all(t["token"] == real_weights.tokenizer.decode([t["id"]]) for t in res["neg"])


def test_cache_round_trip(tiny_weights, tmp_path, monkeypatch):
    first = V.project_all(tiny_weights, k=40, root=tmp_path, progress=False)
    path = V.cache_path(tiny_weights.fingerprint(), True, 40, tmp_path)
    assert path.exists() and path.parent.name == "vocab" and "-norm-k40" in path.name

    def fail(*a, **k):
        raise AssertionError("recomputed instead of loading the cache")

    monkeypatch.setattr(V, "project_matrix", fail)
    again = V.project_all(tiny_weights, k=40, root=tmp_path)
    smaller = V.project_all(tiny_weights, k=10, root=tmp_path)  # served by the k=40 table
    for s in ("pos", "neg"):
        np.testing.assert_array_equal(first.ids[s], again.ids[s])
        np.testing.assert_array_equal(first.scores[s], again.scores[s])
        np.testing.assert_array_equal(first.ids[s][:, :, :10], smaller.ids[s])
    with pytest.raises(AssertionError):  # the raw (no final norm) table is a different cache entry
        V.project_all(tiny_weights, k=40, final_norm=False, root=tmp_path)


@pytest.mark.parametrize("layer,index,match", [(3, 0, r"layer 3 .*0\.\.2"), (-1, 0, r"layer -1"),
                                               (0, 40, r"neuron 40 .*0\.\.39"), (1, -2, r"neuron -2")])
def test_bad_neuron(tiny_weights, layer, index, match):
    with pytest.raises(IndexError, match=match):
        V.project_neuron(tiny_weights, layer, index)


def test_bad_k_and_sign(tiny_weights, tmp_path):
    with pytest.raises(ValueError, match="top-k 0"):
        V.project_neuron(tiny_weights, 0, 0, k=0)
    with pytest.raises(ValueError, match="top-k 100000"):
        V.project_neuron(tiny_weights, 0, 0, k=100000)
    proj = V.project_all(tiny_weights, k=30, root=tmp_path, progress=False)
    with pytest.raises(ValueError, match="sign 'up'"):
        proj.top(0, 0, "up")
    with pytest.raises(ValueError, match="top-k 31"):
        proj.top(0, 0, "pos", 31)
