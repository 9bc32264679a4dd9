"""Real SmolVLA checkpoints (hub id or local dir) through LeRobot's own policy and processor code."""

from __future__ import annotations

import contextlib
import io
import sys
from pathlib import Path


def notes_to_stderr():
    """LeRobot's SmolVLA prints construction notes ("Reducing the number of VLM layers …") to stdout;
    stdout is for results (`--json` output), so they go to stderr."""
    return contextlib.redirect_stdout(sys.stderr)


def default_device() -> str:
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


def check_smolvla_dir(root: Path) -> dict:
    """The config of a LeRobot SmolVLA checkpoint dir, or LoadError naming what is wrong with it: LeRobot
    would otherwise fall back to the hub on a bad local file and fail far away from the cause."""
    from core.files import LoadError, check_safetensors, read_json

    cfg = read_json(root / "config.json", "config")
    if cfg.get("type") != "smolvla":
        raise LoadError(f"{root}: not a SmolVLA checkpoint (config.json type is {cfg.get('type')!r})")
    check_safetensors(root / "model.safetensors", "weights file")
    for proc in ("policy_preprocessor.json", "policy_postprocessor.json"):
        steps = read_json(root / proc, "processor config").get("steps", [])
        for step in steps:
            if step.get("state_file"):
                check_safetensors(root / step["state_file"], "processor state file")
    return cfg


def load_smolvla(name_or_dir: str, device: str | None = None):
    """(policy, preprocessor, postprocessor) of a SmolVLA checkpoint dir or hub id, e.g.
    HuggingFaceVLA/smolvla_libero. Bad dirs and failed downloads raise core.files.LoadError."""
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.policies.smolvla.modeling_smolvla import SmolVLAPolicy

    from core.files import hub_error, shape_error

    device = device or default_device()
    local = Path(name_or_dir).expanduser()
    if local.is_dir():
        check_smolvla_dir(local)
    source = str(local) if local.is_dir() else name_or_dir
    notes = io.StringIO()  # LeRobot's construction notes, shown once the load worked: a failure is one line
    try:
        with contextlib.redirect_stdout(notes), _quiet_hub():
            policy = SmolVLAPolicy.from_pretrained(source)
            policy.config.device = device
            policy.to(device).eval()
            overrides = {"device_processor": {"device": device}}
            pre, post = make_pre_post_processors(policy.config, pretrained_path=source,
                                                 preprocessor_overrides=overrides)
    except Exception as e:
        # A hub id (or a checkpoint whose VLM config is a hub id) with no network: one line, not 30 s of
        # retries and a traceback.
        err = hub_error(name_or_dir, e) or (shape_error(local / "model.safetensors", e) if local.is_dir() else None)
        if err is None:
            raise
        raise err from None
    print(notes.getvalue(), end="", file=sys.stderr)
    return policy, pre, post


@contextlib.contextmanager
def _quiet_hub():
    """huggingface_hub logs every retry of a failed request as a warning: the failure is reported once."""
    import logging

    log = logging.getLogger("huggingface_hub")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)
