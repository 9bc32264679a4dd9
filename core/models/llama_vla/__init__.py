"""Magma-style VLA adapter (seed A's model family): a vision encoder's tokens + instruction tokens through
a LLaMA decoder (transformers `LlamaForCausalLM`), actions decoded from action tokens as OpenVLA does.

Same hook names and semantics as `HookedVLA` (`vlm.L{l}.resid_pre|resid_post|mlp.act`), so SAE Lens
LLaMA SAEs (`blocks.{l}.hook_resid_post` = output of `model.layers.{l}`) attach as `vlm.L{l}.resid_post`.
"""

from core.models.llama_vla.actions import ActionBins
from core.models.llama_vla.load import load_llama_vla, save_llama_vla
from core.models.llama_vla.model import LlamaVLA, tiny_llama_vla

__all__ = ["ActionBins", "LlamaVLA", "load_llama_vla", "save_llama_vla", "tiny_llama_vla"]
