import torch

from core.sae.coactivation import (coactivation_figure, coactivation_mass, coactivation_table,
                                   disentangle, disentangle_report, steer_rows, target_effect)
from saetest_helpers import make_sae


def _entangled_sae(d_in=256, d_sae=64, k=6, seed=0):
    """A tied SAE whose F1, F2 decoders lean on F0's: steering F0 co-activates F1 (strong), F2 (weaker)."""
    sae = make_sae(d_in, d_sae, k, seed)
    g = torch.Generator().manual_seed(seed)
    W = torch.randn(d_sae, d_in, generator=g)
    W[1] = W[0] + 1.0 * W[1] / W[1].norm() * W[0].norm()
    W[2] = W[0] * 0.5 + W[2]
    W = W / W.norm(dim=1, keepdim=True)
    with torch.no_grad():
        sae.W_dec.copy_(W)
        sae.W_enc.copy_(W.T)
        sae.b_enc.zero_()
        sae.b_dec.zero_()
    return sae


def _resid(sae, n=200, seed=1):
    g = torch.Generator().manual_seed(seed)
    z = torch.rand(n, sae.cfg.d_sae, generator=g) * (torch.rand(n, sae.cfg.d_sae, generator=g) < 0.08)
    z[:, :3] = 0  # the steered feature and its entangled neighbours start silent
    return z @ sae.W_dec.detach() + 0.01 * torch.randn(n, sae.cfg.d_in, generator=g)


def test_ranking_marks_intended_and_ranks_inadvertent():
    sae = _entangled_sae()
    v = torch.zeros(64)
    v[0] = 1.0
    zb, zs = steer_rows(sae, _resid(sae), v, 3.0)
    df = coactivation_table(zs, zb, intended=[0], top=10)
    assert df.iloc[0]["feature"] == 0 and df.iloc[0]["intended"]
    bad = df[~df["intended"]]
    assert list(bad["feature"][:2]) == [1, 2]  # the stronger entanglement first
    assert list(bad["rank_inadvertent"][:2]) == [1, 2]
    fig = coactivation_figure(df)
    assert fig.data[0].marker.color[0] == "rgb(40,160,60)" and "210,40,40" in fig.data[0].marker.color[1]


def test_disentangling_reduces_coactivation_at_equal_effect():
    sae = _entangled_sae()
    resid = _resid(sae)
    v = torch.zeros(64)
    v[0] = 1.0
    rep = disentangle_report(sae, resid, v, alpha=3.0, k=2, rounds=1)
    assert set(rep["removed"]) == {1, 2}
    assert abs(rep["effect_after"] - rep["effect"]) < 0.02 * abs(rep["effect"])
    assert rep["mass_after"] < 0.75 * rep["mass_before"], rep
    zb, zs = steer_rows(sae, resid, rep["vector"], rep["alpha_after"])
    moved = (zs - zb).mean(0).abs()
    assert moved[1] < 0.1 and moved[2] < 0.1  # the projected-out features no longer move
    # the projected direction is orthogonal to the removed decoders
    d = disentangle(sae, v, [1, 2]) @ sae.W_dec.detach()
    assert torch.allclose(sae.W_dec.detach()[[1, 2]] @ d, torch.zeros(2), atol=1e-5)


def test_mass_and_effect_helpers():
    zb = torch.zeros(4, 8)
    zs = zb.clone()
    zs[:, 0] = 2.0
    zs[:, 5] = -1.0
    v = torch.zeros(8)
    v[0] = 1
    assert coactivation_mass(zs, zb, [0]) == 1.0 and target_effect(zs, zb, v) == 2.0
