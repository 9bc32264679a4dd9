"""Is attribution patching's linear estimate right? Real activation patching on a sample of neurons.

For each sampled neuron and frame: the neuron's "−" activation replaced by its "+" one at every position,
the chunk recomputed with the same noise, the metric difference — beside the estimate Σ_t ∂m/∂a·Δa that
core.analysis.attribution averages. `vlalens attribute --check N` reports the correlation.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from core.analysis.attribution import Tap, at_frame, check_aligned, metric_fn, metric_pass, task_of, with_task
from core.analysis.contrasts import contrast_for, contrast_prompts
from core.models.hooks import chunk_noise, hook_name


def check_sample(df, n: int, seed: int = 0) -> list[dict]:
    """n neuron rows: the top n//2 by score plus n - n//2 drawn at random from the rest."""
    neurons = df[df["kind"] == "neuron"]
    top = neurons.head(n // 2)
    rest = neurons.iloc[n // 2:]
    rnd = rest.sample(min(n - len(top), len(rest)), random_state=seed) if len(rest) else rest
    return [dict(layer=int(r.layer), neuron=int(r.neuron), top=i < len(top))
            for i, r in enumerate(list(top.itertuples()) + list(rnd.itertuples()))]


def _patch(index: int, value: torch.Tensor):
    """Set neuron `index` to `value` [T]: its activations over all fires of the point in one chunk,
    concatenated along the tokens (as metric_pass reads them), so fire k gets its own slice."""
    at = [0]

    def fn(act, ctx):
        n = act.shape[1]
        out = act.clone()
        out[0, :, index] = value[at[0]: at[0] + n].to(act.dtype)
        at[0] += n
        return out

    return fn


@torch.no_grad()
def chunk_acts(model, obs, noise, names) -> dict:
    """Activations [T, d] per point over one chunk computation, fires concatenated (as metric_pass)."""
    taps = {n: Tap(grad=False) for n in names}
    with model.hooks(list(taps.items()), editing=False):
        model.action_chunk(obs, noise)
    return {n: torch.cat(t.acts).float() for n, t in taps.items()}


def patching_check(model, metric, frames, rows, contrast=None, noise_seed: int = 0, log=None) -> dict:
    """Linear estimate Σ_t ∂m/∂a·Δa vs real activation patching (the neuron's "−" activation replaced
    by its "+" one at every position, chunk recomputed, metric difference) for each neuron row
    (dicts or a DataFrame with layer, neuron), on each frame. Frame i uses noise seed noise_seed + i,
    as in `attribute`, so the estimate is the one attribute averaged. Correlations over neurons of the
    per-neuron means across frames; `pairs` over every (neuron, frame)."""
    from scipy import stats

    fn = metric_fn(metric)
    if contrast is None:
        contrast = contrast_for(metric, model) if isinstance(metric, str) else None
    rows = rows.to_dict("records") if hasattr(rows, "to_dict") else list(rows)
    rows = [r for r in rows if r.get("kind", "neuron") == "neuron"]
    if len(rows) < 3:
        raise ValueError(f"patching check needs at least 3 neuron rows, got {len(rows)}")
    names = sorted({hook_name("vlm", int(r["layer"]), "mlp.act") for r in rows})
    est = np.zeros((len(rows), len(frames)))
    real = np.zeros_like(est)
    t0 = time.perf_counter()
    for f, obs in enumerate(frames):
        p_text, n_text = contrast_prompts(task_of(obs), contrast)
        o_pos, o_neg = with_task(obs, p_text), with_task(obs, n_text)
        noise, m = chunk_noise(model, noise_seed + f), at_frame(fn, obs)
        _, neg = metric_pass(model, o_neg, m, noise, names)
        pos = chunk_acts(model, o_pos, noise, names)
        with torch.no_grad():
            base = float(m(model.action_chunk(o_neg, noise)))
        for k, r in enumerate(rows):
            name, i = hook_name("vlm", int(r["layer"]), "mlp.act"), int(r["neuron"])
            act, grad, _ = neg[name]
            check_aligned(pos[name], act, task_of(obs))
            est[k, f] = float((grad[:, i] * (pos[name][:, i] - act[:, i])).sum())
            with torch.no_grad(), model.hooks([(name, _patch(i, pos[name][:, i]))]):
                real[k, f] = float(m(model.action_chunk(o_neg, noise))) - base
        if log:
            log(f"[check] frame {f + 1}/{len(frames)}: {len(rows)} patches ({time.perf_counter() - t0:.0f} s)")
    e, r_ = est.mean(1), real.mean(1)

    def corr(a, b):
        if np.std(a) == 0 or np.std(b) == 0:
            return dict(pearson=float("nan"), spearman=float("nan"))
        return dict(pearson=float(stats.pearsonr(a, b)[0]), spearman=float(stats.spearmanr(a, b)[0]))

    top = np.array([bool(r.get("top", False)) for r in rows])
    out = dict(n_neurons=len(rows), n_frames=len(frames), **corr(e, r_),
               pairs=corr(est.ravel(), real.ravel()),
               sign_agreement=float(np.mean(np.sign(e) == np.sign(r_))),
               slope=float(np.polyfit(e, r_, 1)[0]) if np.std(e) > 0 else float("nan"),
               wall_s=round(time.perf_counter() - t0, 1),
               rows=[dict(layer=int(r["layer"]), neuron=int(r["neuron"]), top=bool(t), estimate=float(a),
                          actual=float(b)) for r, t, a, b in zip(rows, top, e, r_)])
    if top.any() and (~top).any():
        out["top_only"] = corr(e[top], r_[top])
    return out
