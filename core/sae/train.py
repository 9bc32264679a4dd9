"""Training a TopK SAE on collected activations with SAE Lens' own `SAETrainer`, and scoring it.

The trainer accepts any iterator of [batch, d_in] tensors, so activations are collected once into
memory (a few hundred thousand rows of 576 floats fit easily) and fed as shuffled minibatches.
"""

from __future__ import annotations

import contextlib
import io
import math
import tempfile
import time
from collections.abc import Iterator

import torch


def batches(acts: torch.Tensor, batch: int, seed: int = 0) -> Iterator[torch.Tensor]:
    """Endless shuffled minibatches (reshuffled each epoch)."""
    g = torch.Generator().manual_seed(seed)
    while True:
        perm = torch.randperm(acts.shape[0], generator=g)
        for i in range(0, len(perm) - batch + 1, batch):
            yield acts[perm[i:i + batch]]


@torch.no_grad()
def evaluate(sae, acts: torch.Tensor, batch: int = 4096) -> dict:
    """Explained variance (1 - SSE/SST over all held-out rows), mean L0, dead-latent fraction, MSE."""
    sse, l0, fired, n = 0.0, 0.0, None, 0
    mean = acts.mean(0)
    sst = float(((acts - mean) ** 2).sum())
    for i in range(0, acts.shape[0], batch):
        x = acts[i:i + batch].to(sae.W_dec.dtype)
        z = sae.encode(x)
        xh = sae.decode(z)
        sse += float(((x - xh).float() ** 2).sum())
        active = z > 0
        l0 += float(active.sum())
        f = active.any(0)
        fired = f if fired is None else fired | f
        n += x.shape[0]
    return dict(explained_variance=1 - sse / sst, l0=l0 / n, dead_fraction=1 - float(fired.float().mean()),
                mse=sse / (n * acts.shape[1]), n_eval=n)


def train_topk(acts: torch.Tensor, d_sae: int = 4096, k: int = 32, total_samples: int | None = None,
               batch: int = 1024, lr: float = 4e-4, seed: int = 0, hook_name: str = "",
               model_name: str = "", progress: bool = False):
    """Train a TopK SAE on rows of `acts` [N, d_in]; returns (inference SAE, training stats)."""
    from sae_lens import SAE
    from sae_lens.config import LoggingConfig, SAETrainerConfig
    from sae_lens.saes.topk_sae import TopKTrainingSAE, TopKTrainingSAEConfig
    from sae_lens.training.sae_trainer import SAETrainer

    torch.manual_seed(seed)
    d_in = acts.shape[1]
    total = total_samples or acts.shape[0] * 2
    cfg = TopKTrainingSAEConfig(
        d_in=d_in, d_sae=d_sae, k=k, dtype="float32", device="cpu",
        # Residual norms differ a lot between layers and models; scaling inputs to sqrt(d_in) makes
        # one lr work everywhere. The factor is folded into the weights at the end of fit().
        normalize_activations="expected_average_only_in",
        aux_loss_coefficient=1.0, decoder_init_norm=0.1,
    )
    cfg.metadata.hook_name = hook_name
    cfg.metadata.model_name = model_name
    sae = TopKTrainingSAE(cfg)
    steps = total // batch
    tcfg = SAETrainerConfig(
        total_training_samples=total, train_batch_size_samples=batch, lr=lr, lr_end=lr / 10,
        lr_scheduler_name="cosineannealing", lr_warm_up_steps=min(50, steps // 10),
        lr_decay_steps=max(1, steps // 3), device="cpu",
        # Latents silent for this many samples count as dead and feed TopK's aux loss.
        dead_feature_window=max(50, steps // 5), feature_sampling_window=max(100, steps // 2),
        logger=LoggingConfig(log_to_wandb=False), n_batches_for_norm_estimate=min(50, max(1, acts.shape[0] // batch)),
    )
    trainer = SAETrainer(cfg=tcfg, sae=sae, data_provider=batches(acts, batch, seed))
    # The bare SAETrainer neither estimates the scale from all data nor initialises b_dec (SAE Lens'
    # LLM runner does): residuals have a large shared mean, and with b_dec = 0 every input picks the
    # same latents (87 % dead, EV 0.14 at L16). Set both here: scale = sqrt(d_in) / mean norm, and
    # b_dec = the mean input in that scaled space (subtracted before encoding).
    scale = math.sqrt(d_in) / float(acts.norm(dim=1).mean())
    trainer.activation_scaler.scaling_factor = scale
    with torch.no_grad():
        sae.b_dec.copy_(acts.mean(0) * scale)
    t0 = time.time()
    # The trainer's tqdm bar goes to stderr; silence it unless asked (keeps --json output clean).
    with contextlib.redirect_stderr(io.StringIO()) if not progress else contextlib.nullcontext():
        trained = trainer.fit()
    wall = time.time() - t0
    # Round-trip through SAE Lens' inference format: what is saved is exactly what gets steered.
    with tempfile.TemporaryDirectory() as tmp:
        trained.save_inference_model(tmp)
        inf = SAE.load_from_disk(tmp)
    inf.eval()
    stats = dict(steps=trainer.n_training_steps, samples=trainer.n_training_samples, wall_s=round(wall, 1),
                 d_sae=d_sae, k=k, lr=lr, batch=batch, d_in=d_in)
    return inf, stats


def drop_outliers(acts: torch.Tensor, ratio: float) -> tuple[torch.Tensor, int]:
    """Rows whose norm is at most `ratio` x the median norm (ratio <= 0 keeps all), and the count dropped."""
    if ratio <= 0:
        return acts, 0
    n = acts.norm(dim=1)
    keep = n <= ratio * n.median()
    return acts[keep], int((~keep).sum())


def split(acts: torch.Tensor, held_out: float = 0.1, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Random row split (train, held-out). Rows of one text are correlated: for an honest held-out
    score, split by text/observation before collecting (as `core.cli.sae train` does)."""
    g = torch.Generator().manual_seed(seed)
    perm = torch.randperm(acts.shape[0], generator=g)
    n_ho = max(1, int(math.ceil(acts.shape[0] * held_out)))
    return acts[perm[n_ho:]], acts[perm[:n_ho]]
