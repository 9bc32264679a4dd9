"""Shared fixtures: the real SmolLM2-135M weights and their full projection (computed once and
cached on disk by fingerprint, so only the first run on a machine pays ~1-2 min), plus tiny random
LanguageWeights in the real unembedding space for everything that needs no real value vectors."""

from __future__ import annotations

import pytest
import torch

from core.models.weights import LanguageWeights


@pytest.fixture(scope="session")
def real_weights():
    from core.models.embedded.smollm2 import load_smollm2
    from core.models.weights import from_causal_lm

    return from_causal_lm(*load_smollm2(), name="smollm2-135m")


@pytest.fixture(scope="session")
def real_proj(real_weights):
    from core.analysis.vocab import project_all

    return project_all(real_weights, k=50, final_norm=True, progress=False)


def token_id(tok, word: str) -> int:
    ids = tok.encode(word, add_special_tokens=False)
    assert len(ids) == 1, f"{word!r} is not one token: {ids}"
    return ids[0]


def planted(real_weights, groups: list[list[str]], n_random: int = 8, seed: int = 0) -> LanguageWeights:
    """One layer whose first len(groups) value vectors are the sums of each group's unembedding
    rows, whitened (cov(U)^-1 (u - mean): the real unembedding is anisotropic, so a plain sum's top
    tokens are the frequent or rare-fragment tokens, not the group) and divided by the final-norm
    gain so the projection sees exactly that; then n_random Gaussian columns."""
    g = torch.Generator().manual_seed(seed)
    u, gain = real_weights.unembed.float(), real_weights.final_norm.float()
    centred = u - u.mean(0)
    inv = torch.linalg.inv(centred.T @ centred / len(u))
    cols = [inv @ sum(centred[token_id(real_weights.tokenizer, w)] for w in grp) / gain for grp in groups]
    noise = torch.randn(u.shape[1], n_random, generator=g) * float(torch.stack(cols).std())
    down = torch.cat([torch.stack(cols, 1), noise], 1)
    return LanguageWeights([down], u, real_weights.final_norm, real_weights.tokenizer, name="planted")


@pytest.fixture(scope="session")
def tiny_weights(real_weights):
    """3 layers x 40 neurons, d_model 8, random; the real tokenizer only names the tokens."""
    g = torch.Generator().manual_seed(1)
    down = [torch.randn(8, 40, generator=g) for _ in range(3)]
    unembed = torch.randn(real_weights.unembed.shape[0], 8, generator=g)
    gain = torch.rand(8, generator=g) + 0.5
    return LanguageWeights(down, unembed, gain, real_weights.tokenizer, name="tiny")


@pytest.fixture(scope="session")
def plant():
    """The `planted` builder, as a fixture (test modules here are not an importable package)."""
    return planted


@pytest.fixture(scope="session")
def tok_id():
    return token_id
