"""The open-loop scan of a residual direction (core/analysis/directions.py): per layer and α, how much the
predicted chunk's metric moves when α·v is added, beside the prompt's own effect and random directions of the
same norm at the same place (the draws of `random-dir:`). One batched forward pass per frame and layer scores
the direction and all its random draws at every α.

A z against n random directions is a spread, not a test: the best of 13 layers beats it by chance. What the
scan reports as evidence is an empirical rank p: where the direction's score falls among its random
directions' scores, the best layer's against each random direction's own best layer (so choosing the layer is
paid for); with n draws the smallest p is 1/(n + 1). The random directions are isotropic (cov="iso") or drawn
from the residual's covariance (cov="resid")."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from core.analysis.directions import Direction, check_fits, check_positions, position_mask, random_direction
from core.models.hooks import chunk_noise, hook_name


# ----- scan: open-loop effect per layer --------------------------------------------------------

def _batched(obs: dict, n: int) -> dict:
    """The observation repeated n times along a batch dim (one forward pass scores n edits)."""
    out = {}
    batched = any(k.startswith("observation.images.") and torch.as_tensor(v).ndim == 4 for k, v in obs.items())
    for k, v in obs.items():
        if k == "task":
            t = v[0] if isinstance(v, (list, tuple)) else v
            out[k] = [t] * n
        elif isinstance(v, (torch.Tensor, np.ndarray)):
            t = torch.as_tensor(v)
            t = t if batched else t[None]
            out[k] = t[:1].expand(n, *t.shape[1:]).contiguous()
        else:
            out[k] = v
    return out


def chunk_metrics(model, obs, fn, noise, hook: str | None = None, edits: torch.Tensor | None = None,
                  positions: str = "all") -> np.ndarray:
    """Metric of the predicted chunk for each row of `edits` [B, d] added at `hook`, `positions` (one batch)."""
    n = 1 if edits is None else len(edits)

    def add(act, ctx):
        mask = position_mask(model, positions, act.shape[1], ctx.pad_mask)
        return act + mask[..., None].to(act.dtype) * edits[:, None, :].to(act.dtype)

    hooks = [] if edits is None else [(hook, add)]
    nz = None if noise is None else noise.expand(n, *noise.shape[1:])
    with torch.no_grad(), model.hooks(hooks):
        chunks = model.predict_chunk(_batched(obs, n), noise=nz)
    chunks = torch.as_tensor(np.asarray(chunks)).reshape(n, -1, model.info.action_dim)
    return np.array([float(fn(c)) for c in chunks])


def scan(model, d: Direction, frames, alphas=(-10, -5, 5, 10), n_random: int = 10, layers=None,
         positions: str | None = None, metric: str | None = None, cov: str = "iso", noise_seed: int = 0, log=None):
    """Per layer and α, the open-loop effect m(α·v) − m(0) of the direction (mean over frames) beside the
    prompt effect and n_random random directions of the same norm at the same α and positions (draws 0…n−1
    of `random-dir:…#draw`). Returns a DataFrame: layer, alpha, effect, prompt_effect (m(+) − m(0) for α > 0,
    m(−) − m(0) for α < 0), ratio = effect ÷ prompt_effect, rand_mean, rand_sd, z = (effect − rand_mean) ÷ rand_sd,
    p = the rank p of the effect among the random ones the α's way. `df.attrs`: best_layer (best_layer(df)) and
    best_p, its rank p among the random directions' best layers (rank_p), beside the settings."""
    import pandas as pd

    from core.analysis.attribution import at_frame, metric_fn, task_of, with_task
    from core.analysis.contrasts import base_instruction, contrast_prompts

    if isinstance(n_random, bool) or not isinstance(n_random, int) or n_random < 2:
        raise ValueError(f"n_random={n_random!r}: expected an int >= 2 (a z-score needs a spread)")
    alphas = [float(a) for a in alphas]
    if not alphas or any(not np.isfinite(a) or a == 0 for a in alphas):
        raise ValueError(f"alphas {alphas}: expected nonzero finite numbers")
    metric = metric or d.metric
    fn = metric_fn(metric)
    positions = check_positions(positions or d.positions)
    layers = [int(l) for l in (layers if layers is not None else d.layers)]
    for l in layers:
        check_fits(d, model, l)
    frames = list(frames)
    if not frames:
        raise ValueError("no frames to scan on")
    t0 = time.perf_counter()
    base, pos, neg = [], [], []
    eff = {l: np.zeros((len(alphas), 1 + n_random)) for l in layers}
    for i, obs in enumerate(frames):
        noise, f = chunk_noise(model, noise_seed + i), at_frame(fn, obs)
        task = task_of(obs)
        plain_obs = with_task(obs, base_instruction(task))
        m0 = chunk_metrics(model, plain_obs, f, noise)[0]
        p_text, n_text = contrast_prompts(task, d.contrast)
        base.append(m0)
        pos.append(chunk_metrics(model, with_task(obs, p_text), f, noise)[0])
        neg.append(chunk_metrics(model, with_task(obs, n_text), f, noise)[0])
        for l in layers:
            dirs = torch.stack([d.vector(l).float()] + [random_direction(d, l, j, cov) for j in range(n_random)])
            edits = torch.cat([a * dirs for a in alphas])  # alpha-major: row a*(1+n)+j
            m = chunk_metrics(model, plain_obs, f, noise, hook_name("vlm", l, d.hook), edits, positions)
            eff[l] += (m - m0).reshape(len(alphas), 1 + n_random)
        if log:
            log(f"[scan] frame {i + 1}/{len(frames)} ({time.perf_counter() - t0:.0f} s)")
    nf = len(frames)
    p_eff, n_eff = float(np.mean(pos) - np.mean(base)), float(np.mean(neg) - np.mean(base))
    rows = []
    for l in layers:
        e = eff[l] / nf
        for k, a in enumerate(alphas):
            rand = e[k, 1:]
            sd = float(rand.std(ddof=1))
            prompt = p_eff if a > 0 else n_eff
            rows.append(dict(layer=l, alpha=a, effect=float(e[k, 0]), prompt_effect=prompt,
                             ratio=float(e[k, 0] / prompt) if prompt else float("nan"),
                             rand_mean=float(rand.mean()), rand_sd=sd,
                             z=float((e[k, 0] - rand.mean()) / sd) if sd > 0 else float("nan"),
                             p=float(_rank_p(np.sign(a) * e[k, 0], np.sign(a) * rand))))
    df = pd.DataFrame(rows)
    best, best_p = rank_p(np.stack([eff[l] / nf for l in layers]), alphas)
    df.attrs.update(direction=d.name, metric=metric, positions=positions, cov=cov, n_frames=nf, n_random=n_random,
                    best_layer=int(layers[best]), best_p=best_p,
                    metric_plain=float(np.mean(base)), metric_pos=float(np.mean(pos)), metric_neg=float(np.mean(neg)),
                    contrast=list(d.contrast), wall_s=round(time.perf_counter() - t0, 1))
    return df


def _rank_p(score, others) -> float:
    """(1 + how many of `others` reach `score`) ÷ (1 + their number); a draw that could not be scored (NaN)
    counts as reaching it, and an unscored `score` has no p (NaN)."""
    others = np.asarray(others, dtype=float)
    if not np.isfinite(score):
        return float("nan")
    return float((1 + np.sum(~(others < score))) / (1 + others.size))


def rank_p(effects: np.ndarray, alphas) -> tuple[int, float]:
    """The best layer's index and its rank p. `effects` [layers, alphas, 1 + n]: per layer and α the
    direction's effect (member 0) and its n random directions'. Every member is scored as best_layer scores the
    direction — mean over α of z·sign(α), its z against the other n members — so that the 1 + n are
    exchangeable when the direction is no better than random; the p is the rank of the direction's best score
    among the random directions' own best scores."""
    signs = np.sign(np.asarray(alphas, dtype=float))[None, :]
    scores = np.empty((effects.shape[0], effects.shape[2]))
    with np.errstate(invalid="ignore", divide="ignore"):
        for j in range(effects.shape[2]):
            others = np.delete(effects, j, axis=2)
            z = (effects[:, :, j] - others.mean(2)) / others.std(2, ddof=1)
            scores[:, j] = (z * signs).mean(1)
    scored = np.isfinite(scores)
    if not scored[:, 0].any():
        return 0, float("nan")
    best = np.where(scored, scores, -np.inf).max(0)
    best[~scored.any(0)] = np.nan
    return int(np.where(scored[:, 0], scores[:, 0], -np.inf).argmax()), _rank_p(best[0], best[1:])


def layer_scores(df):
    """Per layer, the mean over the scanned alphas of z·sign(α): how consistently the direction beats its
    random directions the α's way (a Series indexed by layer)."""
    return (df["z"] * np.sign(df["alpha"])).groupby(df["layer"]).mean()


def best_layer(df) -> int:
    """The layer whose direction beats its random directions most consistently (the largest layer_scores)."""
    return int(layer_scores(df).idxmax())


def band_label(df) -> str:
    """What the dotted line is: the random directions' spread, not a threshold the best layer must pass."""
    a = df.attrs
    return (f"{a.get('n_random', '?')} random directions ({a.get('cov', 'iso')}): mean + 2 sd the prompt's way, "
            f"their spread over {a.get('n_frames', '?')} frame(s), not a test")


def plot_scan(df, path: str | Path) -> Path:
    """effect ÷ prompt effect per layer, one line per α, with the random directions' mean + 2 sd (the prompt's
    way) dotted; the title carries the best layer's rank p."""
    import plotly.graph_objects as go

    fig = go.Figure()
    for a, g in df.groupby("alpha"):
        p = g["prompt_effect"]
        fig.add_scatter(x=g["layer"], y=g["effect"] / p, mode="lines+markers", name=f"direction α={a:g}")
        fig.add_scatter(x=g["layer"], y=(g["rand_mean"] + 2 * g["rand_sd"] * np.sign(p)) / p, mode="lines",
                        line=dict(dash="dot", width=1), name=f"α={a:g}: {band_label(df)}", showlegend=True)
    at = df.attrs
    best = f"; best L{at['best_layer']}, rank p = {at['best_p']:.2g}" if "best_p" in at else ""
    fig.update_layout(title=f"{at.get('direction', '')}: open-loop {at.get('metric', '')} effect ÷ "
                      f"prompt effect{best}", xaxis_title="layer", yaxis_title="effect ÷ prompt effect")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".html":
        fig.write_html(str(path), include_plotlyjs=True)
    else:
        fig.write_json(str(path.with_suffix(".json")))
        path = path.with_suffix(".json")
    return path
