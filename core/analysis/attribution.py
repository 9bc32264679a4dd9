"""Causal feature ranking: which VLM neurons (and SAE latents) move an action metric, by attribution patching.

A contrast pair is one frame (image, state) under two instructions that differ only in a manner word
(default "quickly …" vs "slowly …", core.sae.pairs' fast_slow pair). With the flow-matching noise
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

The metric is in real action units: the chunk goes through the policy's own post-processor
(LeRobot's Unnormalizer, plain differentiable tensor ops).
"""

from __future__ import annotations

import json
import random
import sys
import threading
import time
from typing import Callable

import numpy as np
import torch

from core.models.hooks import hook_name
from core.paths import ASSETS
from core.sae.pairs import AXES

# Metric of a real-unit chunk [..., chunk, action_dim] -> scalar (LIBERO: OSC delta xyz, delta axis-angle, gripper).
METRICS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {
    "speed": lambda chunk: chunk[..., :3].norm(dim=-1).mean(),  # mean translation step size
    "vertical": lambda chunk: chunk[..., 2].mean(),  # up (+) / down (−) motion
    "gripper": lambda chunk: chunk[..., -1].mean(),  # LIBERO: −1 open, +1 close
}
RANKS = ("attribution", "grad", "actdiff")
DEFAULT_CONTRAST = AXES["fast_slow"][0]  # ("quickly {t}", "slowly {t}")
FRAME_EVERY = 16  # rollout frames: one every 2 chunks of the embedded policy (n_action_steps 8)
FRAMES_PER_ROLLOUT = 8


# ----- inputs ----------------------------------------------------------------------------------

def metric_fn(metric: str | Callable) -> Callable:
    if callable(metric):
        return metric
    if metric not in METRICS:
        raise ValueError(f"metric {metric!r}: expected one of {', '.join(sorted(METRICS))}")
    return METRICS[metric]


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


def _manners() -> tuple[list[str], list[str]]:
    """Known manner phrases: prefixes (core.sae.collect) and suffixes (the embedded task's height words)."""
    from core.sae.collect import MANNERS

    task = json.loads((ASSETS / "embedded_task.json").read_text())
    suffixes = list(task.get("manner_words", {}).get("height", []))
    return sorted([m for m in MANNERS if m], key=len, reverse=True), sorted(suffixes, key=len, reverse=True)


def base_instruction(task: str) -> str:
    """The instruction without a recorded manner phrase ("quickly pick up …, lifting it high" -> "pick up …")."""
    text = task.strip()
    prefixes, suffixes = _manners()
    for p in prefixes:
        if text.startswith(p):
            text = text[len(p):]
            break
    for s in suffixes:
        if text.endswith(s):
            text = text[: -len(s)]
            break
    return text


def contrast_prompts(task: str, contrast=None) -> tuple[str, str]:
    """(+, −) instructions: templates with {t} (AXES style) or plain prefixes ("quickly ", "slowly ")."""
    pos, neg = contrast or DEFAULT_CONTRAST
    base = base_instruction(task)
    return tuple(t.format(t=base) if "{t}" in t else t + base for t in (pos, neg))


def task_of(obs: dict) -> str:
    t = obs["task"]
    return t[0] if isinstance(t, (list, tuple)) else t


def with_task(obs: dict, text: str) -> dict:
    return {**obs, "task": [text] if isinstance(obs["task"], (list, tuple)) else text}


def frame_noise(model, seed: int) -> torch.Tensor:
    """The fixed flow-matching noise of one frame: [1, chunk, max_action_dim] from a seeded generator."""
    cfg = model.policy.config
    g = torch.Generator().manual_seed(int(seed))
    return torch.randn(1, cfg.chunk_size, cfg.max_action_dim, generator=g).to(model.device)


# ----- frames ----------------------------------------------------------------------------------

def gather_frames(model, n: int, dataset=None, seed: int = 0, synthetic: bool = False, log=None) -> list[dict]:
    """n observations to attribute on: recorded frames from LeRobot datasets (`dataset`: a dir or a
    list, shuffled with `seed`), else frames of the policy's own closed-loop rollouts on the embedded
    task (one every FRAME_EVERY steps, FRAMES_PER_ROLLOUT per rollout, one init state per rollout),
    or with `synthetic` the model's synthetic observations (fast, off-distribution: for tests)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"frames={n!r}: expected an int >= 1")
    task = json.loads((ASSETS / "embedded_task.json").read_text())
    if dataset:
        from core.sae.collect import dataset_observations

        roots = [dataset] if isinstance(dataset, (str, bytes)) or not hasattr(dataset, "__iter__") else list(dataset)
        obs = dataset_observations(roots)
        if len(obs) < n:
            raise ValueError(f"frames={n}: the dataset(s) {[str(r) for r in roots]} hold only {len(obs)} usable frames")
        random.Random(seed).shuffle(obs)
        return obs[:n]
    if synthetic:
        from core.sae.collect import observations_for

        return observations_for(model, [task["instruction"]] * n, seed=seed)
    return _rollout_frames(model, n, task, seed, log or (lambda s: None))


def _rollout_frames(model, n: int, task: dict, seed: int, log) -> list[dict]:
    from core.experiments.rollout import run_rollout
    from core.sim.libero import policy_sim

    steps = FRAME_EVERY * FRAMES_PER_ROLLOUT
    frames: list[dict] = []
    done = threading.Event()  # ends the last rollout as soon as it has given its frames
    sim = policy_sim(model.info, task["suite"], task["task"], init=0, seed=seed, max_steps=steps)
    try:
        k = 0
        while len(frames) < n:
            t0 = time.perf_counter()

            def grab(rec, _poses):
                if (rec["step"] + 1) % FRAME_EVERY == 0 and len(frames) < n and not rec["success_so_far"]:
                    frames.append(sim.observation(render=True))
                    if len(frames) >= n:
                        done.set()

            r = run_rollout(model, sim, steps=steps, seed=seed + k, record_poses=False, on_step=grab,
                            stop_event=done, init=k % sim.n_inits)
            log(f"[attribute] rollout {k} (init {k % sim.n_inits}): {r.metrics['steps']} steps, "
                f"{len(frames)}/{n} frames ({time.perf_counter() - t0:.0f} s)")
            k += 1
            if k > 4 * n:  # every rollout ended before its first frame
                raise RuntimeError(f"rollouts keep ending before step {FRAME_EVERY}: no frames to attribute on")
    finally:
        sim.close()
    return frames


# ----- the differentiable chunk ----------------------------------------------------------------

def action_chunk(model, obs: dict, noise: torch.Tensor) -> torch.Tensor:
    """[chunk, action_dim] in real action units, differentiable (lerobot's predict_action_chunk is
    no_grad): the same calls as its _get_action_chunk, then the policy's post-processor."""
    p = model.policy
    batch = p._prepare_batch(model.prepare(obs))
    images, img_masks = p.prepare_images(batch)
    state = p.prepare_state(batch)
    actions = p.model.sample_actions(images, img_masks, batch["observation.language.tokens"],
                                     batch["observation.language.attention_mask"], state, noise=noise)
    actions = actions[:, :, : p.config.action_feature.shape[0]]
    if p.config.adapt_to_pi_aloha:
        actions = p._pi_aloha_encode_actions(actions)
    return model.postprocessor(actions)[0]


class _Tap:
    """Hook fn recording an activation and adding a zero leaf to it, so autograd yields ∂m/∂act."""

    def __init__(self):
        self.acts, self.leaves, self.mask = [], [], None

    def __call__(self, act, ctx):
        leaf = torch.zeros_like(act, requires_grad=True)
        self.acts.append(act.detach()[0])
        self.leaves.append(leaf)
        self.mask = ctx.pad_mask[0].bool() if ctx.pad_mask is not None else None
        return act + leaf


def metric_pass(model, obs, metric, noise, names) -> tuple[float, dict]:
    """metric value and, per hook point, (activation [T, d], ∂m/∂activation [T, d], valid mask [T])."""
    taps = {n: _Tap() for n in names}
    with torch.enable_grad(), model.hooks(list(taps.items()), editing=False):
        m = metric(action_chunk(model, obs, noise))
        leaves = [leaf for t in taps.values() for leaf in t.leaves]
        grads = iter(torch.autograd.grad(m, leaves, allow_unused=True))
    out = {}
    for n, t in taps.items():
        if not t.acts:
            raise RuntimeError(f"hook point {n} never fired during the chunk")
        # A point that fires more than once (use_cache off) sees one edit per fire: gradients add up.
        g = sum((gi[0] if gi is not None else torch.zeros_like(t.acts[0])) for gi in (next(grads) for _ in t.leaves))
        out[n] = (t.acts[0].float(), g.float(), t.mask)
    return float(m.detach()), out


@torch.no_grad()
def prefix_acts(model, obs, names) -> dict:
    """Activations only (the prefix pass: VLM points do not depend on the noise)."""
    with model.run_with_cache(names) as cache:
        model.run_prefix(obs)
    return {n: cache[n][0][0].float() for n in names}


def check_aligned(m_pos, m_neg, task):
    if m_pos is not None and m_neg is not None and m_pos.shape != m_neg.shape:
        raise ValueError(f"contrast prompts for {task!r} tokenise to {int(m_pos.sum())} vs {int(m_neg.sum())} "
                         f"tokens: attribution patching pairs positions one to one; use words of equal length")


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
            a_pos, a_neg = prefix_acts(model, o_pos, names), prefix_acts(model, o_neg, names)
            mask = model._pad_mask[0].bool()
            for n in names:
                check_aligned(a_pos[n], a_neg[n], task_of(obs))
                diff = (a_pos[n] - a_neg[n])[mask].mean(0)
                acc[n][2] += diff
                acc[n][3] += (diff > 0).float()
            continue
        noise = frame_noise(model, noise_seed + i)
        mn, neg = metric_pass(model, o_neg, fn, noise, all_names)
        mp, pos = metric_pass(model, o_pos, fn, noise, all_names)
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
                    rank=rank, contrast=list(contrast or DEFAULT_CONTRAST), n_frames=nf, layers=layers,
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
    sym = np.where(sign > 0, "+", "-")
    if kind == "neuron":
        ref = [f"L{layer}:{i}{s}" for i, s in zip(idx, sym)]
    else:
        ref = [f"sae:L{layer}/{i}{s}" for i, s in zip(idx, sym)]
    return pd.DataFrame(dict(kind=kind, layer=layer, neuron=idx if kind == "neuron" else None,
                             feature=idx if kind == "sae" else None, sign=sign, score=score,
                             attribution=np.nan if rank == "actdiff" else attr,
                             grad=np.nan if rank == "actdiff" else grad, act_diff=diff, sign_agree=agree, ref=ref))


def log_stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


__all__ = ["METRICS", "RANKS", "DEFAULT_CONTRAST", "attribute", "gather_frames", "action_chunk", "frame_noise",
           "contrast_prompts", "base_instruction", "metric_fn", "parse_layers"]
