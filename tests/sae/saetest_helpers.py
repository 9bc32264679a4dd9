"""Helpers shared by the SAE tests (a uniquely named module: tests/ dirs are not packages)."""

import torch


def make_sae(d_in: int, d_sae: int = 128, k: int = 8, seed: int = 0, hook_name: str = "vlm.L1.resid_post"):
    from sae_lens.saes.topk_sae import TopKSAE, TopKSAEConfig

    torch.manual_seed(seed)
    cfg = TopKSAEConfig(d_in=d_in, d_sae=d_sae, k=k)
    cfg.metadata.hook_name = hook_name
    sae = TopKSAE(cfg)
    with torch.no_grad():  # non-trivial biases so the round trip and error term are exercised
        sae.b_enc.normal_(0, 0.1)
        sae.b_dec.normal_(0, 0.1)
    return sae.eval()
