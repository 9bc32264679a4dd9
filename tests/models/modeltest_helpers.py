"""Helpers shared by the model tests (a uniquely named module: tests/ dirs are not packages)."""

import torch


def small_sae(d_in: int, hook: str, d_sae: int = 64):
    """A random SAE Lens TopK SAE for `hook`, with encoder biases so that some latents fire on any input."""
    from sae_lens.saes.topk_sae import TopKSAE, TopKSAEConfig

    torch.manual_seed(1)
    cfg = TopKSAEConfig(d_in=d_in, d_sae=d_sae, k=8)
    cfg.metadata.hook_name = hook
    sae = TopKSAE(cfg)
    with torch.no_grad():
        sae.b_enc.normal_(0, 0.1)
    return sae.eval()
