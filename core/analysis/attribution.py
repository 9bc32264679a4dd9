"""Causal feature ranking: which VLM neurons (and SAE latents) move an action metric, by attribution patching.

A contrast pair is one frame (image, state) under two instructions that differ only in a manner word
(by default the metric's own, core.analysis.contrasts: "quickly …" vs "slowly …" for speed). With the flow-matching noise
fixed per frame, the predicted chunk is a deterministic, differentiable function of every activation,
and for neuron i of layer l

    attribution = mean over frames of  Σ_t  ∂m/∂a[t, i] (on "−")  ·  (a⁺[t, i] − a⁻[t, i])

is the first-order estimate of how much the metric m changes when that neuron alone is patched from
its "−" value to its "+" value on the "−" prompt (attribution patching: one backward pass scores
every neuron). core.analysis.patching measures the real patch for a sample and reports the correlation.

Positions: the sum runs over every prefix token (image, language, state). A neuron steer edits all
positions too, and with SmolVLA's bidirectional prefix the image and state tokens read the manner
word, so its effect need not sit on the word's own token; padding tokens are masked out of attention
and get zero gradient. Two prompts must tokenise to the same length (positions pair one to one):
"quickly"/"slowly" are two tokens each.

Sign: the direction that raises the metric for a steer, sign(Σ_t ∂m/∂a[t, i]) averaged over frames
and over both prompts: `add` of sign·α at all positions changes m by ≈ α·|Σ_t ∂m/∂a| > 0, and a
clamp to sign·α raises it as long as α exceeds the neuron's usual value. The score is |attribution|
(how much of the contrast's effect runs through the neuron), so a top neuron's attribution and
sign can disagree: its "+" value may lower the metric. With rank="actdiff" (seed A's eq. 1 on
neurons) the score is |mean over frames and valid tokens of a⁺ − a⁻| and the sign is that of the
difference (the direction the "+" prompt moves the neuron); no gradient is taken. rank="grad" ranks by
|Σ_t ∂m/∂a| itself: the metric change per unit of an `add` steer, whatever the contrast does to the
neuron (a neuron can mediate little of the manner word's effect yet steer strongly, and vice versa).

SAE latents (sae=…): at the SAE's hook point R, ∂m/∂z = J_decᵀ ∂m/∂R at z⁻ = enc(R⁻), times
Δz = enc(R⁺) − enc(R⁻), summed over valid tokens — the linear effect of an SAE feature edit that keeps
the reconstruction error (core.sae.intervene's default), so `sign` matches an add-feature steer.

The metric is in real action units: the chunk is the model contract's differentiable
`model.action_chunk(obs, noise)` (SmolVLA: the denoised chunk through LeRobot's own post-processor;
LlamaVLA: the expected bin centre under the softmax over action tokens, its documented surrogate of
the argmax), with the noise of `core.models.hooks.chunk_noise`. The valid-token mask comes with the
hook context. A point that fires more than once per chunk (LlamaVLA: once per decoding pass) is read
over all its fires, concatenated along the tokens.
"""

from __future__ import annotations

import sys
import time
from typing import Callable

import numpy as np
import torch

from core.analysis.contrasts import DEFAULT_CONTRAST, contrast_for, contrast_prompts
from core.models.hooks import chunk_noise, hook_name
from core.models.names import NeuronRef

# Metric of a real-unit chunk [..., chunk, action_dim] -> scalar (LIBERO: OSC delta xyz, delta axis-angle, gripper).
METRICS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {
    "speed": lambda chunk: chunk[..., :3].norm(dim=-1).mean(),  # mean translation step size
    "vertical": lambda chunk: chunk[..., 2].mean(),  # up (+) / down (−) motion
    "gripper": lambda chunk: chunk[..., -1].mean(),  # LIBERO: −1 open, +1 close
}
RANKS = ("attribution", "grad", "actdiff")
TOWARD = "toward:"  # toward:OBJ, a metric of the frame's scene (Toward)


class Toward:
    """`toward:OBJ`: the chunk's mean translation step towards scene object OBJ (action units, + = towards),
    i.e. its end-point displacement towards OBJ over its length. The direction is OBJ's offset from the end
    effector at the frame, read from the simulator (core.sim.libero.OFFSETS_KEY: evaluation only, never a
    policy input), so the metric exists per frame: `at_frame(fn, obs)` gives the chunk metric of one frame.
    LIBERO's OSC translation is in the robot base frame, whose axes are the world's."""

    def __init__(self, word: str):
        from core.sim.objects import object_word

        self.word = object_word(word.strip()) if word.strip() else ""
        if not self.word:
            raise ValueError(f"metric {TOWARD}{word!r}: expected a scene object, e.g. toward:milk")
        self.__name__ = f"{TOWARD}{self.word.replace(' ', '_')}"

    def at(self, obs: dict) -> Callable[[torch.Tensor], torch.Tensor]:
        from core.sim.objects import OFFSETS_KEY, object_word

        offsets = obs.get(OFFSETS_KEY)
        if not offsets:
            raise ValueError(f"metric {self.__name__} needs frames from the simulator (rollout frames or the "
                             "dashboard's); recorded dataset and synthetic frames hold no object positions")
        match = [o for name, o in offsets.items() if object_word(name) == self.word]
        if not match:
            words = ", ".join(sorted(object_word(n).replace(" ", "_") for n in offsets))
            raise ValueError(f"metric {self.__name__}: no {self.word!r} in this scene; its objects are {words}")
        u = torch.as_tensor(np.asarray(match[0], dtype=np.float32))
        u = u / u.norm().clamp_min(1e-6)
        return lambda chunk: (chunk[..., :3] @ u.to(chunk.dtype)).mean()


def metric_fn(metric: str | Callable) -> Callable:
    """A metric by name (METRICS, or toward:OBJ), or a callable as it is; frame metrics need `at_frame`."""
    if callable(metric):
        return metric
    if isinstance(metric, str) and metric.startswith(TOWARD):
        return Toward(metric[len(TOWARD):].replace("_", " "))
    if metric not in METRICS:
        raise ValueError(f"metric {metric!r}: expected one of {', '.join(sorted(METRICS))} or toward:OBJ")
    return METRICS[metric]


def at_frame(fn: Callable, obs: dict) -> Callable:
    """The chunk metric of frame `obs`: `fn` itself, or a frame metric (Toward) bound to the frame's scene."""
    return fn.at(obs) if hasattr(fn, "at") else fn


def parse_layers(layers, model) -> list[int]:
    """None -> the steerable VLM layers; 'A-B', 'a,b,c', an int or a list -> checked layer list."""
    steerable = list(model.info.steerable_vlm_layers)
    if layers is None or layers == "":
        return steerable
    if isinstance(layers, str):
        out = []
        for part in layers.split(","):
            a, _, b = part.strip().partition("-")
            try:
                out += list(range(int(a), int(b) + 1)) if b else [int(a)]
            except ValueError:
                raise ValueError(f"layers {layers!r}: expected A-B or a comma list of ints") from None
        layers = out
    layers = [layers] if isinstance(layers, (int, np.integer)) else list(layers)
    bad = [l for l in layers if l not in steerable]
    if bad or not layers:
        raise ValueError(f"layers {bad or layers}: out of range: steerable VLM layers are "
                         f"{steerable[0]}..{steerable[-1]}")
    return sorted(set(int(l) for l in layers))


def task_of(obs: dict) -> str:
    t = obs["task"]
    return t[0] if isinstance(t, (list, tuple)) else t


def with_task(obs: dict, text: str) -> dict:
    return {**obs, "task": [text] if isinstance(obs["task"], (list, tuple)) else text}


# ----- the differentiable chunk (model.action_chunk) ------------------------------------------

def valid_tokens(act, ctx) -> torch.Tensor | None:
    """[T] the valid tokens of one fire (row 0), None where the point has no pad mask (the expert)."""
    return ctx.pad_mask[0].bool() if ctx.pad_mask is not None else None


class Tap:
    """Hook fn recording an activation and adding a zero leaf to it, so autograd yields ∂m/∂act; `mask(act,
    ctx)` gives each fire's tokens to keep (default: the valid ones)."""

    def __init__(self, grad: bool = True, mask: Callable = valid_tokens):
        self.grad, self.mask_of, self.acts, self.leaves, self.masks = grad, mask, [], [], []

    def __call__(self, act, ctx):
        self.acts.append(act.detach()[0])
        self.masks.append(self.mask_of(act, ctx))
        if not self.grad:
            return None
        leaf = torch.zeros_like(act, requires_grad=True)
        self.leaves.append(leaf)
        return act + leaf

    def mask(self):
        return None if any(m is None for m in self.masks) else torch.cat(self.masks)


def metric_pass(model, obs, metric, noise, names, mask: Callable = valid_tokens) -> tuple[float, dict]:
    """metric value and, per hook point, (activation [T, d], ∂m/∂activation [T, d], mask [T]): `mask(act,
    ctx)` per fire, by default the valid tokens.

    A point that fires more than once is read over all its fires, concatenated along the tokens: a
    decoder's later passes (LlamaVLA: one per further action token) hold further positions; a prefix
    that is recomputed (SmolVLA with use_cache off) repeats equal activations, whose gradients then add
    up in every sum over positions."""
    taps = {n: Tap(mask=mask) for n in names}
    with torch.enable_grad(), model.hooks(list(taps.items()), editing=False):
        m = metric(model.action_chunk(obs, noise))
        leaves = [leaf for t in taps.values() for leaf in t.leaves]
        grads = iter(torch.autograd.grad(m, leaves, allow_unused=True))
    out = {}
    for n, t in taps.items():
        if not t.acts:
            raise RuntimeError(f"hook point {n} never fired during the chunk")
        g = [gi[0] if gi is not None else torch.zeros_like(a) for a, gi in zip(t.acts, (next(grads) for _ in t.leaves))]
        out[n] = (torch.cat(t.acts).float(), torch.cat(g).float(), t.mask())
    return float(m.detach()), out


@torch.no_grad()
def prefix_acts(model, obs, names) -> tuple[dict, torch.Tensor | None]:
    """({point: activation [T, d]}, valid mask [T] or None) of the prefix pass alone (VLM points do not
    depend on the noise); the mask comes with the hook context."""
    taps = {n: Tap(grad=False) for n in names}
    with model.hooks(list(taps.items()), editing=False):
        model.run_prefix(obs)
    return {n: t.acts[0].float() for n, t in taps.items()}, next(iter(taps.values())).masks[0]


def check_aligned(m_pos, m_neg, task):
    """Positions pair one to one: the same length and, for token masks, the same valid tokens (a padded
    prefix has one length whatever the prompt, so the count of valid tokens tells unequal prompts apart)."""
    if m_pos is None or m_neg is None:
        return
    masks = m_pos.dtype == torch.bool and m_neg.dtype == torch.bool
    if m_pos.shape != m_neg.shape or (masks and not torch.equal(m_pos, m_neg)):
        n_pos, n_neg = (int(m.sum()) if masks else len(m) for m in (m_pos, m_neg))
        raise ValueError(f"contrast prompts for {task!r} tokenise to {n_pos} vs {n_neg} tokens: attribution "
                         f"patching pairs positions one to one; use words of equal length (a direction's CAA "
                         f"takes any pair: vlalens direction build --contrast POS NEG)")


# ----- ranking ---------------------------------------------------------------------------------

def _load_sae(sae, model):
    if sae is None:
        return None, None
    from core.sae.saes import check_width, hook_name_of, load_sae

    if isinstance(sae, str):
        sae = load_sae(sae or None)
    hook = hook_name_of(sae)
    if not hook:
        raise ValueError(f"{getattr(sae, 'source', 'SAE')}: its metadata names no hook point")
    model.check_hook(hook, editing=False)
    check_width(sae, model.info.d_model, hook)
    return sae, hook


def _sae_terms(sae, neg, pos):
    """(attribution, gradient sum, mean Δz) [d_sae] of one frame from the SAE hook's taps, and the
    gradient sums of the two prompts."""
    (r_neg, g_neg, mask), (r_pos, g_pos, _) = neg, pos
    valid = mask if mask is not None else torch.ones(len(r_neg), dtype=torch.bool)
    dt = sae.W_dec.dtype
    with torch.enable_grad():
        z_neg = sae.encode(r_neg[valid].to(dt)).detach().requires_grad_(True)
        recon = sae.decode(z_neg)
        gz_neg, = torch.autograd.grad(recon, z_neg, grad_outputs=g_neg[valid].to(recon.dtype))
        z_pos = sae.encode(r_pos[valid].to(dt)).detach().requires_grad_(True)
        recon = sae.decode(z_pos)
        gz_pos, = torch.autograd.grad(recon, z_pos, grad_outputs=g_pos[valid].to(recon.dtype))
    dz = (z_pos - z_neg).detach().float()
    g_neg, g_pos = gz_neg.float().sum(0), gz_pos.float().sum(0)
    return (gz_neg.float() * dz).sum(0), (g_neg + g_pos) / 2, dz.mean(0), (g_neg, g_pos)


def attribute(model, metric, frames, contrast=None, rank: str = "attribution", layers=None, sae=None,
              noise_seed: int = 0, log=None):
    """Score every `vlm.L{l}.mlp.act` neuron of `layers` (default: the steerable ones) and every latent
    of `sae` (an SAE, a name/dir, "" for the default SAE; None: none) for `metric` on `frames`.

    Returns a DataFrame sorted by score (desc): kind (neuron|sae), layer, neuron, feature, sign (±1,
    the direction that raises the metric; for rank="actdiff" the "+" prompt's direction), score,
    attribution, grad (mean Σ_t ∂m/∂a), act_diff (mean over valid tokens of a⁺ − a⁻), sign_agree (share
    of frames × prompts whose own gradient, or for actdiff difference, has that sign), ref. `df.attrs`
    holds the run's settings and the mean metric on the "+" and "−" prompts (the language effect)."""
    import pandas as pd

    if rank not in RANKS:
        raise ValueError(f"rank {rank!r}: expected one of {', '.join(RANKS)}")
    fn = metric_fn(metric)
    layers = parse_layers(layers, model)
    frames = list(frames)
    if not frames:
        raise ValueError("no frames to attribute on")
    sae, sae_hook = _load_sae(sae, model)
    if contrast is None:
        contrast = contrast_for(metric, model) if isinstance(metric, str) else DEFAULT_CONTRAST
    names = [hook_name("vlm", l, "mlp.act") for l in layers]
    all_names = names + ([sae_hook] if sae_hook and sae_hook not in names else [])
    d = model.info.d_mlp
    # per unit: attribution, gradient sum, act diff, share of (frame, prompt) runs where the steer direction is +
    acc = {n: torch.zeros(4, d) for n in names}
    sae_acc = torch.zeros(4, sae.cfg.d_sae) if sae is not None else None
    m_pos, m_neg = [], []
    t0 = time.perf_counter()
    for i, obs in enumerate(frames):
        p_text, n_text = contrast_prompts(task_of(obs), contrast)
        o_pos, o_neg = with_task(obs, p_text), with_task(obs, n_text)
        if rank == "actdiff":
            (a_pos, _), (a_neg, mask) = prefix_acts(model, o_pos, names), prefix_acts(model, o_neg, names)
            for n in names:
                check_aligned(a_pos[n], a_neg[n], task_of(obs))
                valid = mask if mask is not None else torch.ones(len(a_neg[n]), dtype=torch.bool)
                diff = (a_pos[n] - a_neg[n])[valid].mean(0)
                acc[n][2] += diff
                acc[n][3] += (diff > 0).float()
            continue
        noise, f = chunk_noise(model, noise_seed + i), at_frame(fn, obs)
        mn, neg = metric_pass(model, o_neg, f, noise, all_names)
        mp, pos = metric_pass(model, o_pos, f, noise, all_names)
        m_neg.append(mn)
        m_pos.append(mp)
        for n in names:
            (an, gn, mask), (ap, gp, mask_p) = neg[n], pos[n]
            check_aligned(mask_p, mask, task_of(obs))
            delta = ap - an
            valid = mask if mask is not None else torch.ones(len(an), dtype=torch.bool)
            acc[n] += torch.stack([(gn * delta).sum(0), (gn + gp).sum(0) / 2, delta[valid].mean(0),
                                   ((gn.sum(0) > 0).float() + (gp.sum(0) > 0).float()) / 2])
        if sae is not None:
            attr, grad, dz, g_runs = _sae_terms(sae, neg[sae_hook], pos[sae_hook])
            sae_acc += torch.stack([attr, grad, dz, ((g_runs[0] > 0).float() + (g_runs[1] > 0).float()) / 2])
        if log and (i + 1) % 8 == 0:
            log(f"[attribute] {i + 1}/{len(frames)} frames ({time.perf_counter() - t0:.0f} s)")
    nf = len(frames)
    rows = []
    for l, n in zip(layers, names):
        rows.append(_frame_rows(acc[n] / nf, rank, kind="neuron", layer=l))
    if sae is not None:
        rows.append(_frame_rows(sae_acc / nf, rank, kind="sae", layer=int(sae_hook.split(".")[1][1:])))
    df = pd.concat(rows, ignore_index=True).sort_values("score", ascending=False, kind="stable").reset_index(drop=True)
    df.attrs.update(metric=metric if isinstance(metric, str) else getattr(metric, "__name__", "custom"),
                    rank=rank, contrast=list(contrast), n_frames=nf, layers=layers,
                    sae=getattr(sae, "source", None), sae_hook=sae_hook, noise_seed=noise_seed,
                    positions="sum over all prefix tokens (see core/analysis/attribution.py)",
                    metric_pos=float(np.mean(m_pos)) if m_pos else None,
                    metric_neg=float(np.mean(m_neg)) if m_neg else None,
                    wall_s=round(time.perf_counter() - t0, 2))
    return df


def _frame_rows(acc: torch.Tensor, rank: str, kind: str, layer: int):
    import pandas as pd

    attr, grad, diff, share_pos = (acc[k].numpy().astype(np.float64) for k in range(4))
    steer_dir = diff if rank == "actdiff" else grad
    sign = np.where(steer_dir < 0, -1, 1)
    agree = np.where(sign > 0, share_pos, 1 - share_pos)
    score = np.abs({"attribution": attr, "grad": grad, "actdiff": diff}[rank])
    idx = np.arange(len(attr))
    if kind == "neuron":  # the one spelling of a signed neuron, as a steer names it: L25:1187-
        ref = [str(NeuronRef(layer, int(i), sign=int(s))) for i, s in zip(idx, sign)]
    else:  # an SAE latent and the sign of an add steer that raises the metric
        ref = [f"sae:L{layer}:F{i}{'-' if s < 0 else ''}" for i, s in zip(idx, sign)]
    return pd.DataFrame(dict(kind=kind, layer=layer, neuron=idx if kind == "neuron" else None,
                             feature=idx if kind == "sae" else None, sign=sign, score=score,
                             attribution=np.nan if rank == "actdiff" else attr,
                             grad=np.nan if rank == "actdiff" else grad, act_diff=diff, sign_agree=agree, ref=ref))


def log_stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


__all__ = ["METRICS", "RANKS", "Toward", "at_frame", "attribute", "metric_fn", "parse_layers"]
