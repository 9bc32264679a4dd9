"""SmolVLA's denoising pass with a tenth of LeRobot's tensor ops.

A chunk runs the action expert `num_steps` × 30 layers over 16 tokens: tiny matrix products, so the time
went to the ~300 small ops and the Python around each layer call (expand/reshape copies of K/V, masks
sliced per layer, single-tensor `cat`s, no-op dtype casts, clones). `denoising_forward` computes what
LeRobot's `SmolVLMWithExpertModel.forward` computes for a denoising call (prefix from the K/V cache, the
suffix through the expert) with the same modules, so every hook point fires as it does there, and one
fused attention (`sdpa_attention`, as training uses) instead of LeRobot's eager one: actions equal LeRobot's
to float rounding (~1e-6; tests/models/test_hooked.py), bit-identical from run to run. Every other call
(the prefix pass, training's joint pass, a replaced attention) goes to LeRobot's own forward.
"""

from __future__ import annotations

import types
from contextlib import contextmanager

import lerobot.policies.smolvla.smolvlm_with_expert as lerobot_expert
import torch

from core.models.smolvla.reuse import cached_rope, lerobot_rope


def sdpa_attention(self, attention_mask, batch_size, head_dim, query_states, key_states, value_states):
    """LeRobot's `eager_attention_forward` (K/V expanded to all heads, fp32 softmax) as one fused
    scaled_dot_product_attention with grouped K/V: equal to ~1e-6. `attention_mask` [B, q, k]: boolean
    (True = attend) or an additive float bias."""
    q, k, v = (x.transpose(1, 2).float() for x in (query_states, key_states, value_states))
    out = torch.nn.functional.scaled_dot_product_attention(q, k, v, attn_mask=attention_mask[:, None],
                                                           enable_gqa=True)
    return out.transpose(1, 2).reshape(batch_size, -1, self.num_attention_heads * head_dim).to(value_states.dtype)


def _is_denoising_call(wx, attention_mask, position_ids, past_key_values, inputs_embeds, use_cache,
                       fill_kv_cache) -> bool:
    return (inputs_embeds is not None and len(inputs_embeds) == 2 and inputs_embeds[0] is None
            and inputs_embeds[1] is not None and past_key_values is not None and use_cache and not fill_kv_cache
            and "eager_attention_forward" not in vars(wx))  # a replaced attention (a recorder) must run


def denoising_forward(self, attention_mask=None, position_ids=None, past_key_values=None, inputs_embeds=None,
                      use_cache=None, fill_kv_cache=None):
    """`SmolVLMWithExpertModel.forward`, bound to one instance by `install_denoising_forward`."""
    args = (attention_mask, position_ids, past_key_values, inputs_embeds, use_cache, fill_kv_cache)
    if not _is_denoising_call(self, *args):
        return type(self).forward(self, *args)
    h = inputs_embeds[1]
    batch, n = h.shape[:2]
    head_dim = self.vlm.config.text_config.head_dim
    every = self.self_attn_every_n_layers
    cross_mode = "cross" in self.attention_mode
    prefix_len = attention_mask.shape[2] - n
    # the masks as additive biases, made once per pass: SDPA converts a boolean mask on every call
    bias = torch.zeros(attention_mask.shape, dtype=torch.float32, device=h.device).masked_fill_(
        ~attention_mask, float("-inf"))
    cross_bias = bias[:, -n:, :prefix_len]
    cross_positions = position_ids - position_ids.min(dim=1, keepdim=True).values  # LeRobot's: from 0
    for layer_idx, layer in enumerate(self._expert_layers):
        attn = layer.self_attn
        x = layer.input_layernorm(h).to(attn.q_proj.weight.dtype)
        q = attn.q_proj(x).view(batch, n, -1, attn.head_dim)
        cache = past_key_values[layer_idx]
        if not cross_mode or (every > 0 and layer_idx % every == 0):  # self-attention over prefix + suffix
            k = cached_rope(attn.k_proj(x).view(batch, n, -1, attn.head_dim), position_ids)
            v = attn.v_proj(x).view(batch, n, -1, attn.head_dim)
            k = torch.cat([cache["key_states"], k], dim=1)
            v = torch.cat([cache["value_states"], v], dim=1)
            att = sdpa_attention(self, bias, batch, head_dim, cached_rope(q, position_ids), k, v)
        else:  # cross-attention on the prefix cache, through the expert's own K/V projections
            pk, pv = cache["key_states"], cache["value_states"]
            k = attn.k_proj(pk.view(*pk.shape[:2], -1)).view(*pk.shape[:2], -1, attn.head_dim)
            v = attn.v_proj(pv.view(*pv.shape[:2], -1)).view(*pv.shape[:2], -1, attn.head_dim)
            att = sdpa_attention(self, cross_bias, batch, head_dim, cached_rope(q, cross_positions), k, v)
        mid = attn.o_proj(att.to(attn.o_proj.weight.dtype)) + h
        h = layer.mlp(layer.post_attention_layernorm(mid)) + mid
    return [None, self.lm_expert.norm(h)], past_key_values


def install_denoising_forward(vlm_with_expert) -> bool:
    """Route this model's denoising calls through `denoising_forward`; False (LeRobot's forward kept) when
    some VLM layer has no expert layer, a layout it does not handle."""
    wx = vlm_with_expert
    expert_layers = wx.get_model_layers([wx.get_vlm_model().text_model, wx.lm_expert])[1]
    if any(layer is None for layer in expert_layers) or len(expert_layers) != wx.num_vlm_layers:
        return False
    wx._expert_layers = expert_layers
    wx.forward = types.MethodType(denoising_forward, wx)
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
