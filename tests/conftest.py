"""Shared fixtures: the real embedded model and a tiny real-architecture SmolVLA checkpoint, each built
once per test session (no mocks: these are the real LeRobot classes with real or small weights)."""

from __future__ import annotations

import warnings

import pytest
import torch

warnings.filterwarnings("ignore", message=".*tokenizer class.*")
# One torch thread: tests share the 2 cores with Ray workers and subprocesses, and torch's default of
# 2 threads per process is then 8-20x slower (measured); results are bit-identical only at equal counts.
torch.set_num_threads(1)


@pytest.fixture(scope="session")
def embedded_model():
    from core.models import load_model

    return load_model(None, device="cpu")


@pytest.fixture(scope="session")
def tiny_smolvla_dir(tmp_path_factory):
    """A SmolVLA of the real architecture (SmolVLM text+vision, action expert) with random weights,
    saved with save_pretrained like a hub checkpoint, processors included."""
    import torch
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.policies.smolvla.modeling_smolvla import SmolVLAPolicy

    from core.models.embedded.build import build_vlm_dir, policy_config

    root = tmp_path_factory.mktemp("tiny_smolvla")
    vlm = build_vlm_dir(root / "vlm", text_overrides=dict(hidden_size=64, intermediate_size=128, num_hidden_layers=4,
                                                          num_attention_heads=4, num_key_value_heads=2, head_dim=16),
                        vision=dict(hidden_size=32, intermediate_size=64, num_hidden_layers=1,
                                    num_attention_heads=2, image_size=32, patch_size=16))
    cfg = policy_config(vlm, num_vlm_layers=4, expert_width_multiplier=0.5, chunk_size=4, n_action_steps=4,
                        num_steps=2, resize_imgs_with_padding=(32, 32))
    torch.manual_seed(0)
    policy = SmolVLAPolicy(cfg)
    pre, post = make_pre_post_processors(policy.config, dataset_stats=None)
    out = root / "checkpoint"
    policy.save_pretrained(out)
    pre.save_pretrained(out)
    post.save_pretrained(out)
    return out


@pytest.fixture(scope="session")
def tiny_model(tiny_smolvla_dir):
    from core.models import load_model

    return load_model(str(tiny_smolvla_dir), device="cpu")
