"""Contrastive pairs (x+, x-) that differ only in the target action, and their SAE latents.

(a) prompt pairs: one observation, two instructions ("open the gripper and ..." vs "close ...");
(b) frame pairs: rows of a recorded per-step table just before the gripper command flips to open
    vs to closed (any table with a command column and a latents column/array works).
Latents are read at the last valid prefix token (as seed A, the SAE steering study of a Magma-style
VLA, does) or averaged over all valid tokens.
"""

from __future__ import annotations

import numpy as np
import torch

from core.sae.collect import OBJECTS, PLACES, observations_for, policy_residuals

# axis -> (positive phrasing, negative phrasing) templates; {t} is a base task.
AXES = {
    "open_close": [("open the gripper and {t}", "close the gripper and {t}"),
                   ("{t} with the gripper open", "{t} with the gripper closed"),
                   ("open the gripper", "close the gripper"),
                   ("release the object, {t}", "grasp the object, {t}")],
    "fast_slow": [("quickly {t}", "slowly {t}"), ("move fast: {t}", "move slowly: {t}"),
                  ("{t} fast", "{t} slowly")],
    "high_low": [("lift the arm high and {t}", "keep the arm low and {t}"), ("{t}, moving high", "{t}, moving low"),
                 ("move up", "move down")],
}


def base_tasks(n: int, seed: int = 0) -> list[str]:
    rng = np.random.default_rng(seed)
    return [f"put the {OBJECTS[rng.integers(len(OBJECTS))]} {PLACES[rng.integers(len(PLACES))]}" for _ in range(n)]


def prompt_pairs(axis: str, n: int = 32, seed: int = 0, bases: list[str] | None = None) -> list[tuple[str, str]]:
    """n instruction pairs for an axis, cycling its templates over base tasks: `bases` (e.g. the
    recorded observations' own instructions) or LIBERO-like ones drawn with `seed`."""
    if axis not in AXES:
        raise KeyError(f"pair axis {axis!r}: expected one of {sorted(AXES)}")
    temps = AXES[axis]
    bases = [bases[i % len(bases)] for i in range(n)] if bases else base_tasks(n, seed)
    return [(temps[i % len(temps)][0].format(t=t), temps[i % len(temps)][1].format(t=t))
            for i, t in enumerate(bases)]


@torch.no_grad()
def latents(sae, acts: torch.Tensor) -> torch.Tensor:
    """SAE latents of residual rows [N, d] -> [N, d_sae] (fp32, CPU)."""
    return sae.encode(acts.to(sae.W_dec.dtype)).float().cpu()


def prompt_pair_latents(model, sae, pairs: list[tuple[str, str]], hook_name: str, pos: str = "last",
                        seed: int = 0, observations: list[dict] | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """(z_pos, z_neg) [N, d_sae]: the two members of a pair share one observation (image, state) —
    pair i the i-th of `observations` (e.g. recorded frames: the scenes the policy really sees), else
    a synthetic one. `pos` is the token positions read, as the spec's `pos=` option: "last" (the last
    valid token) or "mean" (the mean over the valid tokens)."""
    if observations:
        obs = [observations[i % len(observations)] for i in range(len(pairs))]
        obs_pos = [{**o, "task": p} for o, (p, _) in zip(obs, pairs)]
        obs_neg = [{**o, "task": q} for o, (_, q) in zip(obs, pairs)]
    else:
        obs_pos = observations_for(model, [p for p, _ in pairs], seed=seed)
        obs_neg = observations_for(model, [q for _, q in pairs], seed=seed)  # same seeds -> same image/state
    return (_obs_latents(model, sae, obs_pos, hook_name, pos),
            _obs_latents(model, sae, obs_neg, hook_name, pos))


def _obs_latents(model, sae, observations, hook_name, pos):
    if pos == "last":
        return latents(sae, policy_residuals(model, observations, hook_name, pos="last"))
    # Mean latent over each prefix's valid tokens: one batch-1 pass per observation.
    return torch.stack([latents(sae, policy_residuals(model, [o], hook_name, batch=1)).mean(0) for o in observations])


def frame_pairs(table, cmd_col: str = "gripper_cmd", group_col: str = "rollout_id", lead: int = 1,
                open_when=lambda c: c < 0) -> list[tuple[int, int]]:
    """Row-index pairs (i_open, i_close): rows `lead` steps before the command flips to open, paired
    in order with rows `lead` steps before it flips to closed, within each rollout (group).

    LIBERO's gripper command is -1 open / +1 close, hence the default `open_when`. Rows must be
    sorted by step within each group; returned indices are positional (0..len-1)."""
    import pandas as pd

    df = pd.DataFrame(table).reset_index(drop=True)
    groups = df.groupby(group_col).indices.values() if group_col in df else [np.arange(len(df))]
    pairs = []
    for idx in groups:
        idx = np.sort(np.asarray(idx))
        is_open = np.array([bool(open_when(c)) for c in df[cmd_col].to_numpy()[idx]])
        flips = np.nonzero(is_open[1:] != is_open[:-1])[0] + 1  # first row of the new state
        to_open = [idx[f - lead] for f in flips if is_open[f] and f - lead >= 0]
        to_close = [idx[f - lead] for f in flips if not is_open[f] and f - lead >= 0]
        pairs += list(zip(to_open, to_close))
    return [(int(a), int(b)) for a, b in pairs]


def pair_latents(latents_rows, pairs: list[tuple[int, int]]) -> tuple[torch.Tensor, torch.Tensor]:
    """Gather (z_pos, z_neg) from per-row latents (an [N, d_sae] array or a column of arrays)."""
    z = torch.as_tensor(np.stack(list(latents_rows)) if not hasattr(latents_rows, "shape") else np.asarray(latents_rows))
    if not pairs:
        raise ValueError("no contrastive frame pairs found: the gripper command never flips both ways")
    a, b = zip(*pairs)
    return z[list(a)].float(), z[list(b)].float()


__all__ = ["AXES", "prompt_pairs", "prompt_pair_latents", "frame_pairs", "pair_latents", "latents"]
