"""SmolVLA's two passes of a chunk — the VLM over the prefix, the expert over the suffix — in far fewer
tensor ops than LeRobot's forward.

A chunk runs the VLM once and the action expert `num_steps` × 30 layers over 16 tokens: tiny matrix
products, so much of the time went to small ops and the Python around each layer call (K/V expand copies,
masks sliced per layer, single-tensor `cat`s, no-op dtype casts, clones). `fast_forward` computes what
LeRobot's `SmolVLMWithExpertModel.forward` computes for those two calls with the same modules in the same
order, so every hook point fires as it does there, and with one fused attention (`sdpa_attention`, as
training uses) instead of LeRobot's eager one: actions equal LeRobot's to float rounding (~1e-7;
tests/models/test_hooked.py), bit-identical from run to run. Every other call (training's joint pass, a
replaced attention) goes to LeRobot's own forward; `lerobot_path` runs LeRobot's code for a block.
"""

from __future__ import annotations

import types
from contextlib import contextmanager

import lerobot.policies.smolvla.smolvlm_with_expert as lerobot_expert
import torch

from core.models.smolvla.reuse import cached_rope, lerobot_rope, self_attention_layer


def sdpa_attention(self, attention_mask, batch_size, head_dim, query_states, key_states, value_states):
    """LeRobot's `eager_attention_forward` (K/V expanded to all heads, fp32 softmax) as one fused
    scaled_dot_product_attention with grouped K/V: equal to ~1e-6. `attention_mask` [B, q, k]: boolean
    (True = attend) or an additive float bias."""
    q, k, v = (x.transpose(1, 2).float() for x in (query_states, key_states, value_states))
    out = torch.nn.functional.scaled_dot_product_attention(q, k, v, attn_mask=attention_mask[:, None],
                                                           enable_gqa=True)
    return out.transpose(1, 2).reshape(batch_size, -1, self.num_attention_heads * head_dim).to(value_states.dtype)


def _mask_bias(attention_mask: torch.Tensor) -> torch.Tensor:
    """A boolean attention mask as the additive bias LeRobot's eager attention amounts to (its fill value,
    not -inf: a padded query row, masked everywhere, stays uniform and finite), made once per pass because
    SDPA would convert a boolean mask on every call."""
    bias = torch.zeros(attention_mask.shape, dtype=torch.float32, device=attention_mask.device)
    return bias.masked_fill_(~attention_mask, torch.finfo(torch.float32).min)


def decoder_layer(layer, h, attend):
    """One decoder layer as LeRobot's forward runs it: norm, projections, `attend(q, x)` (the attention's
    output), o_proj and the residual, norm, MLP and the residual; every call a module call, so hooks fire."""
    attn = layer.self_attn
    x = layer.input_layernorm(h).to(attn.q_proj.weight.dtype)
    att = attend(attn.q_proj(x).view(*x.shape[:2], -1, attn.head_dim), x)
    mid = attn.o_proj(att.to(attn.o_proj.weight.dtype)) + h
    return layer.mlp(layer.post_attention_layernorm(mid)) + mid


def _prefix_pass(self, attention_mask, position_ids, h):
    """The VLM over the prefix, filling the K/V cache (K after RoPE, as LeRobot stores it)."""
    batch, head_dim, bias, cache = h.shape[0], self.vlm.config.text_config.head_dim, _mask_bias(attention_mask), {}
    for layer_idx, layer in enumerate(self._vlm_layers):
        attn = layer.self_attn

        def attend(q, x, layer_idx=layer_idx, attn=attn):
            k = cached_rope(attn.k_proj(x).view(*x.shape[:2], -1, attn.head_dim), position_ids)
            v = attn.v_proj(x).view(*x.shape[:2], -1, attn.head_dim)
            cache[layer_idx] = {"key_states": k, "value_states": v}
            return sdpa_attention(self, bias, batch, head_dim, cached_rope(q, position_ids), k, v)

        h = decoder_layer(layer, h, attend)
    return [self.get_vlm_model().text_model.norm(h), None], cache


def _denoising_pass(self, attention_mask, position_ids, past_key_values, h):
    """The expert over the suffix, reading the prefix from the cache."""
    batch, n = h.shape[:2]
    head_dim = self.vlm.config.text_config.head_dim
    bias = _mask_bias(attention_mask)
    cross_bias = bias[:, -n:, : attention_mask.shape[2] - n]
    cross_positions = position_ids - position_ids.min(dim=1, keepdim=True).values  # LeRobot's: from 0
    for layer_idx, layer in enumerate(self._expert_layers):
        attn, cache = layer.self_attn, past_key_values[layer_idx]

        if self_attention_layer(self, layer_idx):  # over prefix + suffix
            def attend(q, x, attn=attn, cache=cache):
                k = cached_rope(attn.k_proj(x).view(batch, n, -1, attn.head_dim), position_ids)
                v = attn.v_proj(x).view(batch, n, -1, attn.head_dim)
                k = torch.cat([cache["key_states"], k], dim=1)
                v = torch.cat([cache["value_states"], v], dim=1)
                return sdpa_attention(self, bias, batch, head_dim, cached_rope(q, position_ids), k, v)
        else:  # cross-attention on the prefix cache, through the expert's own K/V projections
            def attend(q, x, attn=attn, cache=cache):
                pk, pv = cache["key_states"], cache["value_states"]
                k = attn.k_proj(pk.view(*pk.shape[:2], -1)).view(*pk.shape[:2], -1, attn.head_dim)
                v = attn.v_proj(pv.view(*pv.shape[:2], -1)).view(*pv.shape[:2], -1, attn.head_dim)
                return sdpa_attention(self, cross_bias, batch, head_dim, cached_rope(q, cross_positions), k, v)

        h = decoder_layer(layer, h, attend)
    return [None, self.lm_expert.norm(h)], past_key_values


def fast_forward(self, attention_mask=None, position_ids=None, past_key_values=None, inputs_embeds=None,
                 use_cache=None, fill_kv_cache=None):
    """`SmolVLMWithExpertModel.forward` for the two calls of a chunk (bound to one instance by
    `install_fast_forward`); every other call, and any call while the attention is replaced (a recorder
    must see it), goes to LeRobot's forward."""
    args = (attention_mask, position_ids, past_key_values, inputs_embeds, use_cache, fill_kv_cache)
    plain = (inputs_embeds is not None and len(inputs_embeds) == 2 and use_cache
             and "eager_attention_forward" not in vars(self))
    prefix, suffix = inputs_embeds if plain else (None, None)
    if plain and suffix is None and prefix is not None and fill_kv_cache and past_key_values is None:
        return _prefix_pass(self, attention_mask, position_ids, prefix)
    if plain and prefix is None and suffix is not None and not fill_kv_cache and past_key_values is not None:
        return _denoising_pass(self, attention_mask, position_ids, past_key_values, suffix)
    return type(self).forward(self, *args)


def install_fast_forward(vlm_with_expert) -> bool:
    """Route this model's prefix and denoising passes through `fast_forward`; False (LeRobot's forward
    kept) when some VLM layer has no expert layer, a layout it does not handle."""
    wx = vlm_with_expert
    wx._vlm_layers, wx._expert_layers = wx.get_model_layers([wx.get_vlm_model().text_model, wx.lm_expert])
    if any(layer is None for layer in wx._expert_layers) or len(wx._expert_layers) != wx.num_vlm_layers:
        return False
    wx.forward = types.MethodType(fast_forward, wx)
    return True


@contextmanager
def lerobot_path(vlm_with_expert):
    """Within the block this model computes chunks with LeRobot's own code: its forward and attention, its
    RoPE, its K/V projections at every step (the reference the fast path is checked and timed against)."""
    wx = vlm_with_expert
    saved = {m: vars(m)["forward"] for m in [wx, *wx.lm_expert.modules()] if "forward" in vars(m)}
    rope = lerobot_expert.apply_rope
    for m in saved:
        del m.forward
    lerobot_expert.apply_rope = lerobot_rope
    try:
        yield
    finally:
        lerobot_expert.apply_rope = rope
        for m, forward in saved.items():
            m.forward = forward
