"""Work LeRobot's SmolVLA repeats within one action chunk, done once, with bit-identical results.

A chunk is one VLM prefix pass and `num_steps` denoising passes of the expert over the same prefix
K/V cache. LeRobot recomputes, on every layer call of every pass:
- the RoPE angles (arange, pow, sin, cos) of the same positions: `cached_rope` keeps them per position
  set;
- in the expert's cross-attention layers, the expert's K/V projections of the prefix cache, identical in
  every denoising step: `reuse_prefix_projections` computes them at the first step of a chunk.
What it saves, beside the fast passes of denoise.py: benchmarks/bench_models.py --floor, figures in
docs/benchmarks.md.
"""

from __future__ import annotations

import functools

import torch
from torch.utils.weak import WeakIdKeyDictionary

import lerobot.policies.smolvla.smolvlm_with_expert as lerobot_expert

lerobot_rope = lerobot_expert.apply_rope


@functools.lru_cache(maxsize=16)
def _angles(positions: bytes, shape: tuple, d: int, max_wavelength: float) -> tuple[torch.Tensor, torch.Tensor]:
    """sin and cos of the RoPE angles, computed exactly as LeRobot's apply_rope does, laid out for
    cached_rope's one multiply-add."""
    pos = torch.frombuffer(bytearray(positions), dtype=torch.int64).reshape(shape)
    freq_exponents = (2.0 / d) * torch.arange(d // 2, dtype=torch.float32)
    timescale = max_wavelength**freq_exponents
    radians = pos[..., None].to(torch.float32) / timescale[None, None, :].to(torch.float32)
    radians = radians[..., None, :]
    sin, cos = torch.sin(radians), torch.cos(radians)
    # x1*cos - x2*sin and x2*cos + x1*sin as one product with [x2, x1]: a - b equals a + (-b) exactly
    return torch.cat([-sin, sin], -1), torch.cat([cos, cos], -1)


def cached_rope(x: torch.Tensor, positions: torch.Tensor, max_wavelength=10_000) -> torch.Tensor:
    """LeRobot's apply_rope (positions [B, L] applied to x [B, L, H, D]) with the angles cached per
    position set. On an accelerator the original runs: the cache key would cost a device sync."""
    if positions.device.type != "cpu" or positions.dtype != torch.int64:
        return lerobot_rope(x, positions, max_wavelength)
    sin, cos = _angles(positions.contiguous().numpy().tobytes(), tuple(positions.shape), x.shape[-1],
                       max_wavelength)
    x32 = x.to(torch.float32)
    x1, x2 = x32.chunk(2, dim=-1)
    return (x32 * cos + torch.cat([x2, x1], -1) * sin).to(x.dtype)


def install_cached_rope() -> None:
    """Every SmolVLA in this process uses cached_rope (LeRobot's layers call the module's apply_rope)."""
    lerobot_expert.apply_rope = cached_rope


def _memoized(linear: torch.nn.Linear):
    """`linear.forward` that gives its earlier output again for the same input view of the same tensor
    (same weights): the prefix K/V a chunk's denoising steps share. Entries die with the cache tensor."""
    forward = linear.forward
    memo = WeakIdKeyDictionary()

    def memoized(x: torch.Tensor) -> torch.Tensor:
        root = x if x._base is None else x._base
        key = (tuple(x.shape), x.stride(), x.storage_offset(), linear.weight._version, torch.is_grad_enabled())
        hit = memo.get(root)
        if hit is not None and hit[0] == key:
            return hit[1]
        out = forward(x)
        memo[root] = (key, out)
        return out

    return memoized


def self_attention_layer(vlm_with_expert, i: int) -> bool:
    """Whether the expert's layer `i` attends over prefix + suffix (self-attention) rather than reading the
    prefix cache through its own K/V projections (cross-attention): LeRobot's forward's rule."""
    every = vlm_with_expert.self_attn_every_n_layers
    return "cross" not in vlm_with_expert.attention_mode or (every > 0 and i % every == 0)


def reuse_prefix_projections(vlm_with_expert) -> None:
    """Memoise the K/V projections of the expert's cross-attention layers (those that read the prefix
    cache)."""
    wx = vlm_with_expert
    expert_layers = wx.get_model_layers([wx.get_vlm_model().text_model, wx.lm_expert])[1]
    for i, layer in enumerate(expert_layers):
        if layer is not None and not self_attention_layer(wx, i):
            for proj in (layer.self_attn.k_proj, layer.self_attn.v_proj):
                proj.forward = _memoized(proj)
