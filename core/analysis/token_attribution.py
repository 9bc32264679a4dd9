"""Token-type attribution: how much of a contrast's effect on an action metric flows through each input.

For a contrast pair (the same frame under a "+" and a "−" instruction, core.analysis.contrasts) and the
residual stream R_l at `vlm.L{l}.resid_pre`, the attribution of prefix token t at layer l is

    a[l, t] = ∂m/∂R_l[t] (on "−") · (R_l⁺[t] − R_l⁻[t])

the first-order estimate of the metric change from patching that token's residual from "−" to "+"
(attribution patching, as core.analysis.attribution does per neuron). Summed per token group — each
camera's image tokens, each instruction word, the state token — it says where the effect runs at each
layer: at layer 0 only the words differ between the prompts; deeper, the bidirectional prefix carries
the manner word into the image and state tokens. A layer's total is Σ_t a[l, t] over every valid token,
summed on its own (not from the groups), so that the groups summing to it checks that they cover every
token; at layer 0, where patching every token's residual is running the "+" prompt, the total is the
first-order estimate of m(+) − m(−). The two prompts must tokenise to the same length (positions pair one
to one).
"""

from __future__ import annotations

import time

import numpy as np
import torch

from core.models.hooks import chunk_noise, hook_name


def words(tokens: list[str], valid: list[bool]) -> list[int]:
    """Word index of each token (−1 for padding): a token that starts with a space or follows
    nothing starts a new word."""
    out, w = [], -1
    for tok, ok in zip(tokens, valid):
        if not ok:
            out.append(-1)
            continue
        if w < 0 or tok.startswith((" ", "\n")):
            w += 1
        out.append(w)
    return out


def token_groups(model, mask: torch.Tensor | None, other: list[str] | None = None) -> list[tuple[str, list[int]]]:
    """[(group name, prefix positions)] of the last prefix pass: "image:<camera>" per camera (the image tokens
    split evenly in camera order), "image:rest" for the image tokens such a split leaves over (a model's
    extra image tokens), "word<i>:<text>" per instruction word ("word0:quickly|slowly" where `other`, the
    other prompt's text tokens, differs), "state". Every valid position is in one group; padding in none."""
    layout = model.prefix_layout()
    t_total = layout["state"].stop
    valid = [True] * t_total if mask is None else mask[:t_total].tolist()
    groups = []
    image = list(range(layout["image"].start, layout["image"].stop))
    cams = model.info.cameras
    per = len(image) // max(len(cams), 1)
    blocks = [(cam.removeprefix("observation.images."), image[k * per:(k + 1) * per]) for k, cam in enumerate(cams)]
    blocks.append(("rest", image[len(cams) * per:]))
    for cam, block in blocks:
        block = [p for p in block if valid[p]]
        if block:
            groups.append((f"image:{cam}", block))
    text = list(range(layout["text"].start, layout["text"].stop))
    tokens = model.text_tokens()
    index = words(tokens, [valid[p] for p in text])
    for w in range(max(index, default=-1) + 1):
        pos = [p for p, i in zip(text, index) if i == w]
        word = "".join(tokens[p - text[0]] for p in pos).strip()
        if other is not None:
            alt = "".join(other[p - text[0]] for p in pos).strip()
            word = word if alt == word else f"{alt}|{word}"
        groups.append((f"word{w}:{word}", pos))
    state = [p for p in range(layout["state"].start, layout["state"].stop) if valid[p]]
    if state:
        groups.append(("state", state))
    return groups


def attribute_tokens(model, metric, frames, contrast=None, layers=None, noise_seed: int = 0, log=None):
    """DataFrame, one row per (layer, group): attribution (mean over frames), share (of the layer's
    total), total (the layer's Σ_t a over every valid token, mean over frames), n_tokens. `df.attrs`: metric
    on the two prompts (their difference is what layer 0's total estimates), settings."""
    import pandas as pd

    from core.analysis.attribution import at_frame, check_aligned, metric_fn, metric_pass, parse_layers, prefix_acts, \
        task_of, with_task
    from core.analysis.contrasts import contrast_for, contrast_prompts

    fn = metric_fn(metric)
    contrast = contrast or (contrast_for(metric, model) if isinstance(metric, str) else None)
    layers = parse_layers(layers, model)
    frames = list(frames)
    if not frames:
        raise ValueError("no frames to attribute on")
    names = [hook_name("vlm", l, "resid_pre") for l in layers]
    acc: dict[tuple[int, str], float] = {}
    totals = dict.fromkeys(layers, 0.0)
    sizes: dict[str, int] = {}
    m_pos, m_neg = [], []
    t0 = time.perf_counter()
    for i, obs in enumerate(frames):
        p_text, n_text = contrast_prompts(task_of(obs), contrast)
        o_pos, o_neg = with_task(obs, p_text), with_task(obs, n_text)
        pos, mask_p = prefix_acts(model, o_pos, names)
        tokens_pos = model.text_tokens()
        noise, f = chunk_noise(model, noise_seed + i), at_frame(fn, obs)
        with torch.no_grad():
            m_pos.append(float(f(model.action_chunk(o_pos, None if noise is None else noise.clone()))))
        mn, neg = metric_pass(model, o_neg, f, noise, names)
        m_neg.append(mn)
        mask = neg[names[0]][2]
        t = model.prefix_layout()["state"].stop
        check_aligned(mask_p, None if mask is None else mask[:t], task_of(obs))
        groups = token_groups(model, mask, other=tokens_pos)
        valid = slice(t) if mask is None else mask[:t].bool()
        for l, n in zip(layers, names):
            act, grad, _ = neg[n]
            per_token = (grad[:t] * (pos[n][:t] - act[:t])).sum(-1)
            totals[l] += float(per_token[valid].sum())
            for g, positions in groups:
                acc[(l, g)] = acc.get((l, g), 0.0) + float(per_token[positions].sum())
                sizes[g] = len(positions)
        if log and (i + 1) % 8 == 0:
            log(f"[attribute --by token] {i + 1}/{len(frames)} frames ({time.perf_counter() - t0:.0f} s)")
    nf = len(frames)
    df = pd.DataFrame([dict(layer=l, group=g, attribution=v / nf, n_tokens=sizes[g]) for (l, g), v in acc.items()])
    df["total"] = df["layer"].map(totals) / nf
    df["share"] = np.where(df["total"] != 0, df["attribution"] / df["total"].where(df["total"] != 0, 1), 0.0)
    df.attrs.update(metric=metric if isinstance(metric, str) else getattr(metric, "__name__", "custom"),
                    contrast=list(contrast) if contrast else None, n_frames=nf, layers=layers, noise_seed=noise_seed,
                    metric_pos=float(np.mean(m_pos)), metric_neg=float(np.mean(m_neg)),
                    hook="vlm.L{l}.resid_pre", wall_s=round(time.perf_counter() - t0, 2))
    return df


def kind_of(group: str) -> str:
    """"image:…" -> "image", "word3:…" -> "text", "state" -> "state"."""
    return "text" if group.startswith("word") else group.split(":")[0]


def by_kind(df):
    """Per layer, the attribution summed per token type (image / text / state) and its share."""
    out = df.assign(kind=df["group"].map(kind_of)).groupby(["layer", "kind"], as_index=False)["attribution"].sum()
    out["share"] = out["attribution"] / out.groupby("layer")["attribution"].transform("sum").replace(0, np.nan)
    return out


def headline(kinds, metric: str) -> str:
    """One line for `by_kind`'s table: the largest token type's share of |attribution| over all layers and the
    layers that hold 90 % of it, e.g. "speed: 99.6 % through text tokens, 90 % of it in layers 0–6"."""
    a = kinds.assign(mag=kinds["attribution"].abs())
    total = float(a["mag"].sum())
    if total == 0:
        return f"{metric}: no attribution (the two prompts give the same chunk)"
    per_kind = a.groupby("kind")["mag"].sum()
    kind = str(per_kind.idxmax())
    per_layer = a[a["kind"] == kind].groupby("layer")["mag"].sum().sort_index()
    cum = per_layer.cumsum() / per_layer.sum()
    last = int(cum.index[int(np.searchsorted(cum.to_numpy(), 0.9))])
    return (f"{metric}: {100 * per_kind[kind] / total:.1f} % through {kind} tokens, 90 % of it in layers "
            f"{int(per_layer.index[0])}–{last}")

