"""What the action expert trains on: every training frame's VLM prefix computed once and kept (the K/V of
each VLM layer, fp16, padded into one tensor per dataset and saved in WORK, memory-mapped when read back),
beside the frame's action chunk. Nothing trainable feeds the prefix (core/training/embedded.py), so the
cache stays valid while the expert trains.
"""

from __future__ import annotations

import functools
import hashlib
import json
from pathlib import Path

import torch

from core.dataset_columns import column


def chunk_targets(ds, chunk: int) -> tuple[torch.Tensor, torch.Tensor]:
    """For every frame: the next `chunk` actions of its episode, padded with the last one, and a mask
    of the real ones (LeRobot's action_is_pad)."""
    actions = torch.as_tensor(column(ds, "action")).float()
    episode = torch.as_tensor(column(ds, "episode_index"))
    n = len(actions)
    raw = torch.arange(n)[:, None] + torch.arange(chunk)[None, :]
    idx = raw.clamp_max(n - 1)
    same = (episode[idx] == episode[:, None]) & (raw < n)
    last = torch.where(same, idx, torch.zeros_like(idx)).max(1, keepdim=True).values
    idx = torch.where(same, idx, last)
    return actions[idx], same


def prefix_kv(policy, b: dict) -> tuple[dict, torch.Tensor]:
    """The VLM's K/V per layer over the prefix of a preprocessed batch `b` (LeRobot's keys: images, language
    tokens and mask, state), and the prefix pad mask."""
    from lerobot.policies.smolvla.modeling_smolvla import make_att_2d_masks

    inner = policy.model
    images, img_masks = policy.prepare_images(b)
    embs, pad, att = inner.embed_prefix(images, img_masks, b["observation.language.tokens"],
                                        b["observation.language.attention_mask"], state=policy.prepare_state(b))
    _, kv = inner.vlm_with_expert.forward(attention_mask=make_att_2d_masks(pad, att),
                                          position_ids=torch.cumsum(pad, 1) - 1, past_key_values=None,
                                          inputs_embeds=[embs, None], use_cache=True, fill_kv_cache=True)
    return kv, pad


@torch.no_grad()
def cache_prefixes(policy, pre, ds, frames: list[int], batch: int = 16, progress=None) -> dict:
    """Per training frame: the VLM's K/V per layer (fp16) and the prefix pad mask."""
    keys, vals, masks = [], [], []
    for start in range(0, len(frames), batch):
        items = [ds[i] for i in frames[start:start + batch]]
        obs = {k: torch.stack([it[k] for it in items]) for k in [*policy.config.image_features, "observation.state"]}
        obs["task"] = [it["task"] for it in items]
        kv, pad = prefix_kv(policy, pre(obs))
        for j in range(len(items)):
            keys.append(torch.stack([kv[l]["key_states"][j] for l in sorted(kv)]).half())
            vals.append(torch.stack([kv[l]["value_states"][j] for l in sorted(kv)]).half())
            masks.append(pad[j])
        if progress:
            progress(min(start + batch, len(frames)), len(frames))
        if start // batch % 64 == 63:  # the forward passes' freed temporaries, between the frames kept
            release_freed_memory()
    return {"keys": keys, "values": vals, "masks": masks}


def pad_cache(cache: dict) -> dict:
    """The cached prefixes as three padded tensors: keys/values [layer, frame, token, head, dim] (fp16) and
    masks [frame, token]. One index then gathers a batch instead of a copy per row. Empties the lists as it
    copies and hands what it freed back to the system as it goes, into tensors left unwritten (so not yet
    resident) until each frame is copied: the process holds about one copy of the cache at any time, not two
    (a 72-episode wrist-camera dataset's padded cache is 6 GB, and a second copy does not fit beside another
    caching process)."""
    keys, values, masks = cache["keys"], cache["values"], cache["masks"]
    n, T = len(masks), max(m.shape[0] for m in masks)
    L, _, H, D = keys[0].shape
    out = {"keys": torch.empty(L, n, T, H, D, dtype=torch.float16), "masks": torch.zeros(n, T, dtype=torch.bool)}
    out["values"] = torch.empty_like(out["keys"])
    for i, m in enumerate(masks):
        t = m.shape[0]
        out["keys"][:, i, :t], out["values"][:, i, :t], out["masks"][i, :t] = keys[i], values[i], m
        out["keys"][:, i, t:] = out["values"][:, i, t:] = 0  # pads are masked out, but NaN garbage times 0 is NaN
        keys[i] = values[i] = None
        if i % 256 == 255:
            release_freed_memory()
    release_freed_memory()
    return out


def release_freed_memory() -> None:
    """Give freed heap memory back to the system (glibc's malloc_trim). Each frame's K/V is a tensor of about
    a megabyte, below glibc's mmap threshold once the forward pass's larger temporaries have raised it, so the
    frames pad_cache frees would stay resident beside the padded copy (measured: a caching process at 14 GB
    for a 6 GB cache, killed for memory). A no-op without glibc."""
    trim = _malloc_trim()
    if trim is not None:
        trim(0)


@functools.cache
def _malloc_trim():
    """glibc's malloc_trim from the process's own symbols, looked up once (None without glibc)."""
    import ctypes

    return getattr(ctypes.CDLL(None), "malloc_trim", None)


def _collate(cache, rows):
    """A batch of cached prefixes as LeRobot's past_key_values (pad tokens masked out). `cache`: one
    pad_cache dict, or a list of them (one per dataset, each padded to its own length): the batch then
    gathers its rows part by part and pads them to the longest part."""
    parts = [cache] if isinstance(cache, dict) else cache
    rows = torch.as_tensor(rows)
    if len(parts) == 1:
        k, v, mask = parts[0]["keys"][:, rows].float(), parts[0]["values"][:, rows].float(), parts[0]["masks"][rows]
    else:
        starts = torch.tensor([0] + [len(p["masks"]) for p in parts]).cumsum(0)
        part_of = torch.searchsorted(starts, rows, right=True) - 1
        L, _, _, H, D = parts[0]["keys"].shape
        T = max(p["masks"].shape[1] for p in parts)
        k, v = torch.zeros(L, len(rows), T, H, D), torch.zeros(L, len(rows), T, H, D)
        mask = torch.zeros(len(rows), T, dtype=torch.bool)
        for i, p in enumerate(parts):
            sel = torch.nonzero(part_of == i)[:, 0]
            if len(sel):
                local, t = rows[sel] - starts[i], p["masks"].shape[1]
                k[:, sel, :t], v[:, sel, :t] = p["keys"][:, local].float(), p["values"][:, local].float()
                mask[sel, :t] = p["masks"][local]
    kv = {l: {"key_states": k[l], "value_states": v[l]} for l in range(k.shape[0])}
    return kv, mask


def cache_rows(cache) -> int:
    """How many frames a cache (one pad_cache dict or a list of them) holds."""
    return sum(len(p["masks"]) for p in ([cache] if isinstance(cache, dict) else cache))


def pad_actions(actions: torch.Tensor, dim: int) -> torch.Tensor:
    out = torch.zeros(*actions.shape[:-1], dim)
    out[..., : actions.shape[-1]] = actions
    return out


def training_frames(ds, frame_stride: int) -> list[int]:
    """Frames whose image was rendered then (as at inference, where a chunk starts on a fresh render), and
    every `frame_stride`-th frame in between with the last image."""
    fresh = column(ds, "observation.camera_fresh").reshape(-1).astype(bool)
    return [i for i in range(len(ds)) if fresh[i] or i % frame_stride == 0]


def prefix_path(work: Path, key: dict, ds) -> Path:
    """Where prefix_phase keeps dataset `ds`'s cached prefixes: named by `key` and the dataset's provenance
    (its vlalens_record.json, else its path)."""
    record_file = Path(ds.root) / "vlalens_record.json"
    origin = json.loads(record_file.read_text()) if record_file.exists() else str(ds.root)
    digest = hashlib.sha256(json.dumps({**key, "dataset": origin}, sort_keys=True, default=str).encode())
    return Path(work) / f"prefixes-{digest.hexdigest()[:12]}.pt"


def prefix_phase(policy, pre, dss, a_stats: dict, frame_stride: int, work: Path, key: dict):
    """The training frames' cached prefixes (one pad_cache part per dataset), targets and pads. Each part is
    saved in `work` under a key of what it depends on (`key`: frame stride, seed, state, vision weights and
    the state statistics the prefix's state token is normalised with; plus the dataset's own provenance),
    so the phase is resumable, a second expert training on the same data skips it, and adding a dataset
    caches only that one. `a_stats`: the action statistics the targets are normalised with.
    Returns (parts, targets, pad, dataset frames)."""
    from tqdm import tqdm

    chunk = policy.config.chunk_size
    parts, targets, pads, n_frames = [], [], [], 0
    for ds in dss:
        path = prefix_path(work, key, ds)
        frames = training_frames(ds, frame_stride)
        if path.exists():  # memory-mapped: the GBs of a full recipe are paged in as batches read them
            part = torch.load(path, mmap=True, weights_only=True)
        else:
            bar = tqdm(total=len(frames), desc="caching VLM prefixes")
            part = pad_cache(cache_prefixes(policy, pre, ds, frames, progress=lambda k, n: bar.update(k - bar.n)))
            bar.close()
            work.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".tmp")
            # torch.save writes tensor by tensor; safetensors' save_file builds the whole file in memory first,
            # a second copy of the cache that pushed a 24 GB machine out of memory beside a test run.
            torch.save(part, tmp)
            tmp.replace(path)  # whole or absent: an interrupted save is never read back
            # Read back memory-mapped like a cached part, so the next dataset's caching does not sit beside
            # this one's GBs in anonymous memory (the page cache can drop them; measured: a process at 14 GB).
            del part
            release_freed_memory()
            part = torch.load(path, mmap=True, weights_only=True)
        if len(part["masks"]) != len(frames):
            raise ValueError(f"{path} holds {len(part['masks'])} frames, expected {len(frames)}: delete it to recache")
        parts.append({k: part[k] for k in ("keys", "values", "masks")})
        t, p = chunk_targets(ds, chunk)
        targets.append(pad_actions((t - a_stats["mean"]) / a_stats["std"], policy.config.max_action_dim)[frames])
        pads.append(p[frames])
        n_frames += len(ds)
    return parts, torch.cat(targets), torch.cat(pads), n_frames


def frame_states(dss, s_stats: dict, frame_stride: int, dim: int) -> torch.Tensor:
    """[frames, dim] every training frame's robot state as the prefix reads it: normalised as LeRobot's
    MEAN_STD normaliser does (its eps 1e-8) and zero-padded to `dim` (max_state_dim), in prefix_phase's order."""
    out = []
    for ds in dss:
        x = torch.as_tensor(column(ds, "observation.state")).float()
        x = (x - s_stats["mean"]) / (s_stats["std"] + 1e-8)
        out.append(pad_actions(x, dim)[training_frames(ds, frame_stride)])
    return torch.cat(out)


def with_state_token(policy, kv: dict, mask: torch.Tensor, state: torch.Tensor) -> dict:
    """`kv` (a batch of cached prefixes) with each row's state token — its last real prefix token — computed
    anew from `state` [B, max_state_dim] through the frozen VLM, so that the state projection trains through
    the VLM as SmolVLA trains it (a fixed random projection reaches the expert through 30 frozen layers as
    a lossy code of the state). The image and language tokens never attend to the state token (LeRobot's
    prefix attention mask), so their cached K/V are exact whatever the projection becomes."""
    import lerobot.policies.smolvla.smolvlm_with_expert as lerobot_expert

    from core.models.hooks import last_token_index
    from core.models.smolvla.denoise import decoder_layer

    vwe = policy.model.vlm_with_expert
    layers = vwe.get_model_layers([vwe.get_vlm_model().text_model, vwe.lm_expert])[0]
    batch, head_dim = mask.shape[0], vwe.vlm.config.text_config.head_dim
    slot = torch.zeros_like(mask)
    slot[torch.arange(batch), last_token_index(mask)] = True
    slot = slot[:, :, None, None]
    position = mask.sum(1, keepdim=True) - 1  # LeRobot's position ids: cumsum(pad) - 1
    h, out = policy.model.state_proj(state)[:, None, :], {}
    for layer_idx, layer in enumerate(layers):
        attn = layer.self_attn

        def attend(q, x, layer_idx=layer_idx, attn=attn):
            k = lerobot_expert.apply_rope(attn.k_proj(x).view(batch, 1, -1, attn.head_dim), position)
            v = attn.v_proj(x).view(batch, 1, -1, attn.head_dim)
            cached = kv[layer_idx]
            out[layer_idx] = {"key_states": torch.where(slot, k, cached["key_states"]),
                              "value_states": torch.where(slot, v, cached["value_states"])}
            return vwe.get_attention_interface()(mask[:, None, :], batch, head_dim, lerobot_expert.apply_rope(q, position),
                                                 out[layer_idx]["key_states"], out[layer_idx]["value_states"])

        h = decoder_layer(layer, h, attend)
    return out
