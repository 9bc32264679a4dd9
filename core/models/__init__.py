"""Model adapters behind one entry point, each implementing `core.models.hooks.VLAModel`:

    load_model(None)                               the embedded SmolVLA-135 (HookedVLA)
    load_model("HuggingFaceVLA/smolvla_libero")    a SmolVLA from the hub (HookedVLA)
    load_model(DIR)                                what DIR holds: a LeRobot SmolVLA checkpoint
                                                   (config.json of type "smolvla") -> HookedVLA, or a
                                                   LlamaVLA checkpoint (llama_vla.json) -> LlamaVLA, or
                                                   a `vlalens train-embedded --out DIR` (expert +
                                                   meta.json) -> HookedVLA, assembled like the default

A bad DIR (no such directory, not a checkpoint, corrupt weights file) or a failed download raises
core.files.LoadError with one line naming it, before anything is built.
"""

from __future__ import annotations

from pathlib import Path

EMBEDDED = "embedded"


def is_expert_dir(path: Path) -> bool:
    """A `vlalens train-embedded --out DIR` (or assets/embedded): the expert's weights and its meta.json."""
    return (path / "expert.safetensors").exists() and (path / "meta.json").exists()


def checkpoint_kind(name_or_dir: str) -> tuple[str, str]:
    """("smolvla" | "llama_vla" | "embedded" | "hub", path or hub id) for a model argument, or LoadError."""
    from core.files import HUB_ID, LoadError, existing_dir, read_json
    from core.models.llama_vla.load import MARKER

    p = Path(name_or_dir).expanduser()
    if not p.exists() and HUB_ID.fullmatch(name_or_dir) and not name_or_dir.startswith((".", "~")):
        return "hub", name_or_dir
    root = existing_dir(name_or_dir)
    if (root / MARKER).exists():
        return "llama_vla", str(root)
    if is_expert_dir(root):
        return "embedded", str(root)
    if not (root / "config.json").exists():
        raise LoadError(f"{root}: not a checkpoint (no config.json of a LeRobot SmolVLA, no {MARKER} of a LlamaVLA)")
    cfg = read_json(root / "config.json", "config")
    if cfg.get("type") == "smolvla":
        return "smolvla", str(root)
    if cfg.get("model_type") in ("magma", "openvla", "llama"):
        raise LoadError(f"{root}: a {cfg['model_type']} checkpoint in Hugging Face layout, not yet a LlamaVLA dir: "
                        f"add {MARKER} (action bins and stats; see core/models/llama_vla/load.py)")
    raise LoadError(f"{root}: not a checkpoint this tool reads (config.json type={cfg.get('type')!r}, "
                    f"model_type={cfg.get('model_type')!r})")


def load_model(name_or_dir: str | None = None, device: str | None = None):
    from core.models.smolvla.load import default_device

    device = device or default_device()
    if name_or_dir in (None, "", EMBEDDED):
        from core.models.embedded.build import materialize

        kind, path, name = "smolvla", str(materialize()), EMBEDDED
    else:
        kind, path = checkpoint_kind(str(name_or_dir))
        name = str(name_or_dir)
        if kind == "embedded":
            from core.models.embedded.build import materialize

            kind, path = "smolvla", str(materialize(asset_dir=Path(path)))
    if kind == "llama_vla":
        from core.models.llama_vla.load import load_llama_vla

        return load_llama_vla(path, device=device, name=name)
    from core.files import read_json
    from core.models.smolvla.model import HookedVLA
    from core.models.smolvla.load import load_smolvla

    policy, pre, post = load_smolvla(path, device)
    extra = Path(path) / "vlalens.json"
    state_keys = read_json(extra, "vlalens.json").get("state_keys") if extra.exists() else None
    return HookedVLA(policy, pre, post, name=name, device=device, state_keys=state_keys)
