"""Real SmolVLA checkpoints (hub id or local dir) through LeRobot's own policy and processor code."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path


def notes_to_stderr():
    """LeRobot's SmolVLA prints construction notes ("Reducing the number of VLM layers …") to stdout;
    stdout is for results (`--json` output), so they go to stderr."""
    return contextlib.redirect_stdout(sys.stderr)


def default_device() -> str:
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


def load_smolvla(name_or_dir: str, device: str | None = None):
    """(policy, preprocessor, postprocessor) of a SmolVLA checkpoint, e.g. HuggingFaceVLA/smolvla_libero."""
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.policies.smolvla.modeling_smolvla import SmolVLAPolicy

    device = device or default_device()
    local = Path(name_or_dir).expanduser()
    if local.exists() and not (local / "config.json").exists():
        raise FileNotFoundError(f"{local} is a directory without config.json: not a LeRobot checkpoint")
    with notes_to_stderr():
        policy = SmolVLAPolicy.from_pretrained(str(local) if local.exists() else name_or_dir)
    policy.config.device = device
    policy.to(device).eval()
    overrides = {"device_processor": {"device": device}}
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(local) if local.exists() else name_or_dir,
                                         preprocessor_overrides=overrides)
    return policy, pre, post
