"""Magma-style VLA adapter: a vision encoder's tokens + instruction tokens through a LLaMA decoder
(transformers `LlamaForCausalLM`), actions read as discretised action tokens.

Same hook names and semantics as `HookedVLA` (`vlm.L{l}.resid_pre|resid_post|mlp.act`), so SAE Lens
LLaMA SAEs (`blocks.{l}.hook_resid_post` = output of `model.layers.{l}`) attach as `vlm.L{l}.resid_post`.
"""

from core.models.llama_vla.model import LlamaVLA, tiny_llama_vla

__all__ = ["LlamaVLA", "tiny_llama_vla"]
