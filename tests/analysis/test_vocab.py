import numpy as np
import pytest
import torch

from core.analysis import vocab as V


def direct_logits(weights, layer, final_norm):
    """[d_mlp, vocab]: every value vector of `layer` against the (gain-scaled) unembedding, one GEMM."""
    u = weights.unembed.float() * (weights.final_norm.float() if final_norm else 1)
    return (u @ weights.down_proj[layer].float()).T


@pytest.mark.parametrize("final_norm", [True, False])
def test_project_all_matches_direct_on_tiny(tiny_weights, tmp_path, final_norm):
    proj = V.project_all(tiny_weights, k=30, final_norm=final_norm, root=tmp_path, progress=False)
    assert proj.ids["pos"].shape == (3, 40, 30) and proj.final_norm is final_norm
    for layer in range(3):
        ref = direct_logits(tiny_weights, layer, final_norm)
        for sign, largest in (("pos", True), ("neg", False)):
            assert_topk_close(proj.scores[sign][layer], proj.ids[sign][layer], ref, 30, largest)


def assert_topk_close(vals, ids, ref, k, largest, tol=1e-5):
    """`vals`/`ids` ([rows, k], best first) are a top-k of `ref` ([rows, vocab], the same scores computed
    another way) to within `tol`: the values those of a plain topk of `ref`; each id where the plain
    topk has it, or swapped with one whose score in `ref` is within `tol` of it (a near-tie, which two
    GEMMs may order either way); distinct ids; and scores that came out exactly equal, lowest id first."""
    vals, ids, ref = torch.as_tensor(vals), torch.as_tensor(ids).long(), torch.as_tensor(ref)
    tol = tol * ref.abs().amax(1, keepdim=True).clamp(min=1)  # relative to each row's largest score
    rv, ri = ref.topk(k, 1, largest=largest)
    assert bool(((vals - rv).abs() <= tol).all()), f"values off a plain topk by {(vals - rv).abs().max().item():.3g}"
    off = (ref.gather(1, ids) - vals).abs()  # each id has the value given beside it
    assert bool((off <= tol).all()), f"an id's score is off its value by {off.max().item():.3g}"
    for r in range(len(ref)):
        assert len(set(ids[r].tolist())) == k, f"row {r}: repeated ids"
        for j in torch.nonzero(ids[r] != ri[r]).flatten().tolist():
            a, b = ref[r, ids[r, j]].item(), ref[r, ri[r, j]].item()
            assert abs(a - b) <= tol[r].item(), \
                f"row {r} rank {j}: id {ids[r, j].item()} ({a}) where topk has {ri[r, j].item()} ({b})"
        tied = (vals[r, 1:] == vals[r, :-1]).nonzero().flatten()
        assert bool((ids[r, tied] < ids[r, tied + 1]).all()), f"row {r}: equal scores not lowest id first"


@pytest.mark.parametrize("vocab", [20000, 20003])  # whole blocks only; a partial last block
def test_blocked_topk_matches_plain_topk_on_large_vocab(vocab):
    """The block-max path (several row tiles) against a plain topk over one GEMM of the whole matrix (other
    kernels: last-bit differences, ~2e-6 on AMD EPYC), including a degenerate row (all scores equal) and
    exact ties in the top (repeated unembedding rows; integer entries, so every kernel sums them exactly)."""
    g = torch.Generator().manual_seed(0)
    a, u = torch.randn(50, 16, generator=g), torch.randn(vocab, 16, generator=g)
    a[5] = torch.arange(16.0) % 3 - 1
    u[11] = u[vocab - 1] = u[7000] = 4 * a[5]  # exact ties at the top of row 5, one in the last (partial) block
    a[3] = 0
    pv, pi, nv, ni = V.topk_rows(a, u, 40, rows=16, block=32)
    full = a @ u.T
    assert pi[5, :3].tolist() == [11, 7000, vocab - 1] and (pv[5, :3] == pv[5, 0]).all()
    noisy = full + (torch.rand(full.shape, generator=g) - 0.5) * 2e-6  # the reference's last bits changed
    for vals, ids, largest in ((pv, pi, True), (nv, ni, False)):
        assert_topk_close(vals, ids, full, 40, largest)
        assert_topk_close(vals, ids, noisy, 40, largest)
    wrong = pi.clone()
    wrong[0, 7] = int(full[0].argsort()[vocab // 2])  # a mid-ranked token: far from rank 7's score
    with pytest.raises(AssertionError):
        assert_topk_close(pv, wrong, full, 40, True)
    swapped = pi.clone()
    swapped[5, :2] = torch.tensor([7000, 11])  # an exact tie in the wrong order
    with pytest.raises(AssertionError, match="lowest id first"):
        assert_topk_close(pv, swapped, full, 40, True)


def test_real_projection_matches_direct(real_weights, real_proj):
    """The cached table (blocked GEMM over all neurons) against each neuron's own GEMV (project_neuron)."""
    assert real_proj.ids["pos"].shape == (30, 1536, 50)
    u = real_weights.unembed.float() * real_weights.final_norm.float()
    for layer, index in [(0, 0), (13, 700), (25, 1187), (29, 1535)]:
        direct = V.project_neuron(real_weights, layer, index, k=50)
        ref = (u @ real_weights.down_proj[layer][:, index].float())[None]
        for sign, largest in (("pos", True), ("neg", False)):
            assert_topk_close(real_proj.scores[sign][layer, index][None], real_proj.ids[sign][layer, index][None],
                              ref, 50, largest)
            assert_topk_close([[t["score"] for t in direct[sign]]], [[t["id"] for t in direct[sign]]], ref, 50,
                              largest)
            top = real_proj.top(layer, index, sign, 5)
            assert [(t["id"], t["token"]) for t in top] == \
                [(int(i), real_weights.tokenizer.decode([int(i)])) for i in real_proj.ids[sign][layer, index, :5]]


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
