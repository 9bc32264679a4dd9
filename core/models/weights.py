"""The language-model weights that value-vector analysis needs, detached from any policy class."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import torch


@dataclass
class LanguageWeights:
    """down_proj[l] is [d_model, d_mlp]: column i is the value vector of neuron i of layer l."""

    down_proj: list[torch.Tensor]
    unembed: torch.Tensor  # [vocab, d_model]; the LM head (tied to embed_tokens in SmolLM2)
    final_norm: torch.Tensor  # [d_model], the final RMSNorm gain
    tokenizer: object
    name: str = ""

    @property
    def n_layers(self) -> int:
        return len(self.down_proj)

    @property
    def d_mlp(self) -> int:
        return self.down_proj[0].shape[1]

    def fingerprint(self) -> str:
        """A short hash of the weights, for caching projections on disk."""
        h = hashlib.sha256()
        for t in [*self.down_proj, self.unembed, self.final_norm]:
            t = t.detach().float().contiguous().cpu()
            h.update(str(tuple(t.shape)).encode())
            # Hash a strided sample plus sums: exact enough to tell checkpoints apart, fast on 50M floats.
            flat = t.view(-1)
            h.update(flat[:: max(1, flat.numel() // 4096)].numpy().tobytes())
            h.update(flat.sum().double().numpy().tobytes())
        return h.hexdigest()[:16]


def from_causal_lm(model, tokenizer, name: str = "") -> LanguageWeights:
    """LanguageWeights of a transformers LlamaForCausalLM-like model (e.g. SmolLM2)."""
    layers = model.model.layers
    return LanguageWeights(
        down_proj=[l.mlp.down_proj.weight.detach() for l in layers],
        unembed=model.lm_head.weight.detach(),
        final_norm=model.model.norm.weight.detach(),
        tokenizer=tokenizer,
        name=name,
    )
