"""Co-activation analysis (Fig. 4 of seed A, the SAE steering study of a Magma-style VLA) and
disentangled steering (beyond the seed).

Co-activation: latent differences steered - unsteered, per row (token, step or rollout mean); features
ranked by mean difference, the intended ones (those the edit writes) marked, the rest inadvertent.

Disentangling: an edit along latent vector v moves the residual by alpha * v @ W_dec; the encoder then
reads that shift on other features too. We remove from the residual shift its components along the
decoder directions of the top-k inadvertent features. Because those directions are SAE features, the
result is again a sparse latent vector v' = v - sum_j c_j e_j (c = least squares) and runs through the
same SaeEdit. alpha is then re-tuned so the effect on the intended features matches before comparing.
"""

from __future__ import annotations

import torch


def intended_of(v: torch.Tensor | None = None, features=()) -> list[int]:
    """Features an edit writes directly: the support of v, or the listed ones. Every other feature
    that moves is inadvertent (this is the one rule; intended_features applies it to steers)."""
    if v is not None:
        return torch.nonzero(v).flatten().tolist()
    return [int(f) for f in features]


def intended_features(steers) -> list[int]:
    """The SAE features the `sae:` steers among `steers` write, in spec order: the listed features, and
    for a steering vector every feature it gives a nonzero weight (intended_of). What the dashboard's
    co-activation panel and `vlalens sae coact` mark as intended."""
    from core.sae.vector import load_vector

    out: list[int] = []
    for s in steers:
        if s.kind != "sae":
            continue
        feats = intended_of(load_vector(s.vector).v) if s.vector else intended_of(features=s.features)
        out += [f for f in feats if f not in out]
    return out


def coactivation_table(z_steered: torch.Tensor, z_base: torch.Tensor, intended=(), top: int = 30):
    """pandas DataFrame ranked by |mean difference|: feature, mean_diff, frac_changed, intended, rank."""
    import pandas as pd

    d = (z_steered.float() - z_base.float()).reshape(-1, z_base.shape[-1])
    mean = d.mean(0)
    changed = (d.abs() > 1e-6).float().mean(0)
    order = torch.argsort(mean.abs(), descending=True)[:top]
    intended = set(int(i) for i in intended)
    rows = [dict(feature=int(i), mean_diff=float(mean[i]), frac_changed=float(changed[i]), intended=int(i) in intended)
            for i in order if float(mean[i].abs()) > 0]
    df = pd.DataFrame(rows, columns=["feature", "mean_diff", "frac_changed", "intended"])
    df["rank_inadvertent"] = (~df["intended"]).cumsum().where(~df["intended"], 0)
    return df


def coactivation_mass(z_steered, z_base, intended) -> float:
    """Mean over rows of sum_j |dz_j| over non-intended features: how much else the edit moves."""
    d = (z_steered.float() - z_base.float()).reshape(-1, z_base.shape[-1]).abs()
    mask = torch.ones(d.shape[1], dtype=torch.bool)
    mask[list(intended)] = False
    return float(d[:, mask].sum(1).mean())


def target_effect(z_steered, z_base, v: torch.Tensor) -> float:
    """Mean latent change projected on the intended direction v (unit): the steer's wanted effect."""
    d = (z_steered.float() - z_base.float()).reshape(-1, z_base.shape[-1])
    u = v.float() / v.float().norm()
    return float((d @ u).mean())


def coactivation_figure(df, title: str = "SAE co-activation: mean latent difference (steered - unsteered)"):
    """Plotly bar chart: intended features green, inadvertent ones red fading with rank."""
    import plotly.graph_objects as go

    n_bad = max(1, int((~df["intended"]).sum()))
    colors = []
    for intended, rank in zip(df["intended"], df["rank_inadvertent"]):
        if intended:
            colors.append("rgb(40,160,60)")
        else:
            fade = 0.25 + 0.75 * (1 - (rank - 1) / n_bad)
            colors.append(f"rgba(210,40,40,{fade:.2f})")
    fig = go.Figure(go.Bar(x=[f"F{f}" for f in df["feature"]], y=df["mean_diff"], marker_color=colors,
                           customdata=df[["frac_changed"]].to_numpy(),
                           hovertemplate="%{x}: %{y:.3f} (changed in %{customdata[0]:.0%} of rows)<extra></extra>"))
    fig.update_layout(title=title, xaxis_title="SAE feature (green: intended, red: inadvertent)",
                      yaxis_title="mean activation difference", template="plotly_white", margin=dict(t=50, b=40))
    return fig


@torch.no_grad()
def steer_rows(sae, resid: torch.Tensor, v: torch.Tensor, alpha: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(z_base, z_steered) for residual rows [N, d] under the latent edit z + alpha*v (error kept),
    re-encoded at the same point: what the SAE itself reads after the edit."""
    x = resid.to(sae.W_dec.dtype)
    z = sae.encode(x)
    x2 = x + sae.decode(z + alpha * v.to(x.dtype)) - sae.decode(z)
    return z.float(), sae.encode(x2).float()


@torch.no_grad()
def disentangle(sae, v: torch.Tensor, coactive: list[int]) -> torch.Tensor:
    """v' = v - sum_j c_j e_j, with c the least-squares coefficients of v's decoded direction on the
    decoder directions of `coactive` features: v' @ W_dec is v @ W_dec minus that projection."""
    if not coactive:
        return v.clone()
    W = sae.W_dec.float()
    if getattr(sae.cfg, "rescale_acts_by_decoder_norm", False):  # decode uses unit-norm rows
        W = W / W.norm(dim=1, keepdim=True).clamp(min=1e-8)
    target = v.float() @ W  # [d]
    C = W[coactive]  # [k, d]
    c = torch.linalg.lstsq(C.T, target[:, None]).solution[:, 0]
    out = v.float().clone()
    out[coactive] -= c
    return out.to(v.dtype)


def _alpha_for_effect(sae, resid, v, direction, want: float, alpha0: float, iters: int = 4) -> float:
    """Alpha at which steering along v has target_effect (along `direction`) `want`; TopK makes the
    effect only piecewise linear in alpha, so rescale a few times."""
    a = alpha0
    for _ in range(iters):
        zb, zs = steer_rows(sae, resid, v, a)
        e = target_effect(zs, zb, direction)
        if abs(e) < 1e-9:
            break
        a = a * want / e
    return a


def disentangle_report(sae, resid: torch.Tensor, v: torch.Tensor, alpha: float, k: int = 8, rounds: int = 2) -> dict:
    """Co-activation mass before and after disentangling at equal effect on the intended features.

    `rounds` repeats (find top-k inadvertent, project them out) since removing some can promote others."""
    intended = intended_of(v)
    zb, zs = steer_rows(sae, resid, v, alpha)
    effect, before = target_effect(zs, zb, v), coactivation_mass(zs, zb, intended)
    removed: list[int] = []
    v2, a2 = v.clone(), alpha
    for _ in range(rounds):
        zb2, zs2 = steer_rows(sae, resid, v2, a2)
        df = coactivation_table(zs2, zb2, intended, top=4 * k + len(intended))
        new = [int(f) for f in df.loc[~df["intended"], "feature"] if int(f) not in removed][:k]
        removed += new
        # Project on the original direction each round (removed grows), then re-match the effect.
        v2 = disentangle(sae, v, removed)
        a2 = _alpha_for_effect(sae, resid, v2, v, effect, a2)
    zb2, zs2 = steer_rows(sae, resid, v2, a2)
    after = coactivation_mass(zs2, zb2, intended)
    return dict(alpha=alpha, effect=effect, mass_before=before, alpha_after=a2,
                effect_after=target_effect(zs2, zb2, v), mass_after=after, removed=removed,
                reduction=1 - after / before if before else 0.0, vector=v2)
