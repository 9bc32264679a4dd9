"""Train the embedded policy's vision tower (SigLIP tower + connector) to show where things are.

No pretrained vision weights exist offline, so the tower learns from rendered frames, with labels from
the simulator: where the policy's camera shows each scene object and the gripper (`LiberoSim.image_points`).
Each of the 16 image tokens covers a 4 x 4 cell of the 128-px image. The tower is trained so that

- a token *is* the word of what its cell holds: the logit that class c (an object's name, "basket",
  "gripper") lies in cell j is the cosine between token j and SmolLM2's own input embedding of c's name
  (scaled, with a per-class bias), trained with binary cross-entropy. The frozen language model then
  reads "milk" in the image in the same space as "milk" in the instruction;
- a small head on each token regresses where in its cell each class's point lies (sub-cell offsets), so
  the tokens also carry the position finer than the cell;
- the tokens keep the RMS of SmolLM2's word embeddings, so the language model reads them in range.

After this phase the tower is frozen (the VLM prefix stays cacheable) and only the action expert trains.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import numpy as np
import torch

from core.training import train_only

GRID = 4  # image tokens per side (128 px / patch 16 / pixel-shuffle 2)


@dataclass(frozen=True)
class VisionRecipe:
    steps: int = 1500
    batch: int = 64
    lr: float = 1e-3
    seed: int = 0
    offset_weight: float = 1.0
    rms_weight: float = 0.1
    holdout: float = 0.1  # episodes held out for the reported accuracy


def token_cells(policy) -> torch.Tensor:
    """[16] the grid cell (row * GRID + col of the policy image) each image token covers, read from the
    connector's own pixel shuffle (so the mapping cannot drift from what the model does)."""
    connector = policy.model.vlm_with_expert.get_vlm_model().connector
    side = int(math.isqrt(policy.model.vlm_with_expert.get_vlm_model().vision_model.embeddings.num_patches))
    scale = connector.scale_factor
    patch = torch.arange(side * side, dtype=torch.float32)
    cell = (patch // side // (side // GRID)) * GRID + (patch % side) // (side // GRID)
    shuffled = connector.pixel_shuffle(cell[None, :, None].repeat(1, 1, 1), scale)[0]  # [tokens, scale^2]
    if not torch.all(shuffled == shuffled[:, :1]):
        raise RuntimeError("an image token mixes patches of several grid cells: the cell labels would be wrong")
    return shuffled[:, 0].long()


def class_embeddings(policy, tokenizer, words: list[str]) -> torch.Tensor:
    """[C, 576] SmolLM2's input embedding of each word as an instruction spells it (" milk"), averaged over
    its tokens."""
    emb = policy.model.vlm_with_expert.get_vlm_model().text_model.embed_tokens.weight
    ids = [tokenizer(" " + w, add_special_tokens=False)["input_ids"] for w in words]
    return torch.stack([emb[torch.as_tensor(i)].mean(0) for i in ids]).detach()


def point_targets(points: np.ndarray, cells: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """From points [N, C, 2] (x, y in [0, 1] of the policy image) the per-token targets: inside [N, 16, C]
    (class c's point in token j's cell), offsets [N, 16, C, 2] (within the cell, in [0, 1]) and a mask of
    visible points [N, C]."""
    p = torch.as_tensor(points, dtype=torch.float32)
    visible = ((p >= 0) & (p < 1)).all(-1)
    grid = (p.clamp(0, 1 - 1e-6) * GRID)
    cell = grid[..., 1].floor() * GRID + grid[..., 0].floor()  # [N, C]
    inside = (cell[:, None, :] == cells[None, :, None].float()) & visible[:, None, :]
    offsets = (grid - grid.floor())[:, None].expand(-1, len(cells), -1, -1)
    return inside.float(), offsets, visible


def tower_parameters(policy):
    vlm = policy.model.vlm_with_expert.get_vlm_model()
    return [*vlm.vision_model.parameters(), *vlm.connector.parameters()]


class Heads(torch.nn.Module):
    """What the training reads off the tokens: cosine logits against the class embeddings, sub-cell offsets."""

    def __init__(self, class_emb: torch.Tensor):
        super().__init__()
        self.register_buffer("class_dir", torch.nn.functional.normalize(class_emb, dim=-1))
        c, d = class_emb.shape
        self.scale = torch.nn.Parameter(torch.tensor(10.0))
        self.bias = torch.nn.Parameter(torch.full((c,), -3.0))
        self.offset = torch.nn.Linear(d, 2 * c)

    def forward(self, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        logits = self.scale * torch.nn.functional.normalize(tokens, dim=-1) @ self.class_dir.T + self.bias
        offsets = torch.sigmoid(self.offset(tokens)).unflatten(-1, (-1, 2))
        return logits, offsets


def image_tokens(policy, images: torch.Tensor) -> torch.Tensor:
    """[B, 16, 576] the connector's tokens for images [B, 3, H, W] in [0, 1], prepared as at inference."""
    batch = {"observation.images.image": images}
    prepared, _ = policy.prepare_images(batch)
    return policy.model.vlm_with_expert.embed_image(prepared[0])


def losses(policy, heads, images, inside, offsets, visible, target_rms, recipe: VisionRecipe) -> dict:
    tokens = image_tokens(policy, images)
    logits, pred = heads(tokens)
    bce = torch.nn.functional.binary_cross_entropy_with_logits(logits, inside)
    pos = inside.bool()
    off = ((pred - offsets) ** 2).sum(-1)[pos].mean() if pos.any() else logits.new_zeros(())
    rms = ((tokens.pow(2).mean(-1).sqrt() / target_rms - 1) ** 2).mean()
    return {"loss": bce + recipe.offset_weight * off + recipe.rms_weight * rms, "bce": bce, "offset": off, "rms": rms}


@torch.no_grad()
def evaluate(policy, heads, images, points, cells, chunk: int = 64) -> dict:
    """Per class: how often the highest-logit token is the point's cell (visible points only), and the
    mean error (fraction of the image width) of the point read as that cell plus its predicted offset."""
    hit, err, n = 0.0, 0.0, 0
    per = np.zeros((points.shape[1], 2))
    for s in range(0, len(images), chunk):
        logits, pred = heads(image_tokens(policy, images[s:s + chunk]))
        inside, _, visible = point_targets(points[s:s + chunk], cells)
        best = logits.argmax(1)  # [N, C] token index
        true = inside.argmax(1)
        cell = cells[best]
        off = torch.gather(pred, 1, best[:, None, :, None].expand(-1, 1, -1, 2))[:, 0]
        xy = torch.stack([cell % GRID, cell // GRID], -1).float() + off
        dist = ((xy / GRID - torch.as_tensor(points[s:s + chunk], dtype=torch.float32)) ** 2).sum(-1).sqrt()
        ok = (best == true) & visible
        per[:, 0] += ok.sum(0).numpy()
        per[:, 1] += visible.sum(0).numpy()
        hit += ok.sum().item()
        err += dist[visible].sum().item()
        n += visible.sum().item()
    return {"cell_accuracy": hit / max(n, 1), "point_error": err / max(n, 1),
            "cell_accuracy_per_class": (per[:, 0] / np.maximum(per[:, 1], 1)).tolist()}


def train_vision(policy, tokenizer, images: torch.Tensor, points: np.ndarray, episode: np.ndarray, words: list[str],
                 recipe: VisionRecipe = VisionRecipe(), log=None, camera: np.ndarray | None = None) -> dict:
    """Train the tower on `images` [N, 3, H, W] in [0, 1] with `points` [N, C, 2] (class order `words`);
    episodes `episode` [N] split for the held-out scores. `camera` [N]: each image's camera key, when there
    are several (the scores are then also given per camera). Leaves the tower frozen; returns the recipe,
    the scores before and after on the held-out episodes, and the minutes it took."""
    t0 = time.time()
    g = torch.Generator().manual_seed(recipe.seed)
    torch.manual_seed(recipe.seed)
    eps = np.unique(episode)
    if len(eps) < 2:
        raise ValueError(f"episodes={len(eps)} is invalid: the vision phase holds whole episodes out, expected at "
                         "least 2 (record more, or pass --vision-steps 0)")
    held = set(np.random.default_rng(recipe.seed).choice(eps, max(1, int(len(eps) * recipe.holdout)), replace=False))
    test = np.isin(episode, list(held))
    train_idx = torch.as_tensor(np.flatnonzero(~test))
    cells = token_cells(policy)
    class_emb = class_embeddings(policy, tokenizer, words)
    heads = Heads(class_emb)
    emb = policy.model.vlm_with_expert.get_vlm_model().text_model.embed_tokens.weight
    target_rms = emb.detach().pow(2).mean(-1).sqrt().mean()
    inside, offsets, visible = point_targets(points, cells)
    params = tower_parameters(policy)
    opt = torch.optim.AdamW([*params, *heads.parameters()], lr=recipe.lr, weight_decay=1e-4)
    warmup = max(1, recipe.steps // 20)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: min(1.0, (s + 1) / warmup) * 0.5 * (1 + math.cos(math.pi * min(1.0, s / recipe.steps))))
    before = evaluate(policy, heads, images[test], points[test], cells)
    train_only(policy, params)
    history = []
    for step in range(recipe.steps):
        rows = train_idx[torch.randint(0, len(train_idx), (recipe.batch,), generator=g)]
        out = losses(policy, heads, images[rows], inside[rows], offsets[rows], visible[rows], target_rms, recipe)
        opt.zero_grad()
        out["loss"].backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        sched.step()
        history.append({k: float(v.detach()) for k, v in out.items()})
        if log:
            log(step, history[-1])
    policy.eval()
    for p in params:
        p.requires_grad_(False)
    after = evaluate(policy, heads, images[test], points[test], cells)
    cameras = sorted(set(camera)) if camera is not None else []
    per_camera = {c: evaluate(policy, heads, images[m], points[m], cells)
                  for c in cameras if (m := test & (camera == c)).any()} if len(cameras) > 1 else {}
    return {"recipe": asdict(recipe), "classes": words, "frames": int(len(images)), "held_out_frames": int(test.sum()),
            **({"after_per_camera": per_camera} if per_camera else {}),
            "held_out_episodes": sorted(int(e) for e in held), "before": before, "after": after,
            # Mean loss over the first and the last tenth of the steps.
            "loss_start": float(np.mean([h["loss"] for h in history[:max(1, len(history) // 10)]])),
            "loss_end": float(np.mean([h["loss"] for h in history[-max(1, len(history) // 10):]])),
            "minutes": (time.time() - t0) / 60}
