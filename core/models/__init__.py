"""Model adapters behind one entry point, each implementing `core.models.hooks.VLAModel`:

    load_model(None)                               the embedded SmolVLA-135 (HookedVLA)
    load_model("HuggingFaceVLA/smolvla_libero")    a SmolVLA from the hub (HookedVLA)
    load_model(DIR)                                what DIR holds: a LeRobot SmolVLA checkpoint
                                                   (config.json of type "smolvla") -> HookedVLA, or a
                                                   LlamaVLA checkpoint (llama_vla.json) -> LlamaVLA, or
                                                   a `vlalens train-embedded --out DIR` (expert +
                                                   meta.json) -> HookedVLA, assembled like the default

A bad DIR (no such directory, not a checkpoint, corrupt weights file) or a failed download raises
core.files.LoadError with one line naming it, before anything is built. Which adapter reads a dir is
a small registry (`register_model(kind, detect, load)`), tried in registration order.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

EMBEDDED = "embedded"


class Adapter:
    """A registered adapter: `detect(dir) -> bool` says whether a checkpoint dir is its kind, `load(path,
    device, name) -> VLAModel` builds it. Both import their heavy modules lazily."""

    def __init__(self, kind: str, detect: Callable[[Path], bool], load: Callable):
        self.kind, self.detect, self.load = kind, detect, load


_ADAPTERS: dict[str, Adapter] = {}


def register_model(kind: str, detect: Callable[[Path], bool], load: Callable) -> None:
    """Make load_model(DIR) build `kind` where detect(DIR) holds (adapters are tried in registration
    order), as SAE Lens registers SAE classes: a third adapter is its folder plus one call of this."""
    if kind in _ADAPTERS:
        raise ValueError(f"model adapter {kind!r} is already registered")
    _ADAPTERS[kind] = Adapter(kind, detect, load)


def is_expert_dir(path: Path) -> bool:
    """A `vlalens train-embedded --out DIR` (or assets/embedded): the expert's weights and its meta.json."""
    return (path / "expert.safetensors").exists() and (path / "meta.json").exists()


def _is_smolvla(root: Path) -> bool:
    from core.files import read_json

    return (root / "config.json").exists() and read_json(root / "config.json", "config").get("type") == "smolvla"


def weights_file(path: str) -> str:
    """The weights file behind a checkpoint dir or hub id (provenance hashes it): DIR/model.safetensors, or
    the hub cache's copy; "" when there is none."""
    p = Path(path).expanduser()
    if p.is_dir():
        return str(p / "model.safetensors") if (p / "model.safetensors").exists() else ""
    try:
        from huggingface_hub import try_to_load_from_cache

        hit = try_to_load_from_cache(str(path), "model.safetensors")
        return hit if isinstance(hit, str) else ""
    except Exception:  # not a hub id, or no cached copy: the hash stays empty
        return ""


def _load_llama_vla(path: str, device: str, name: str):
    from core.models.llama_vla.load import load_llama_vla

    model = load_llama_vla(path, device=device, name=name)
    model.info.weights_file = weights_file(path)
    return model


def _load_smolvla(path: str, device: str, name: str):
    from core.files import read_json
    from core.models.smolvla.load import load_smolvla
    from core.models.smolvla.model import HookedVLA

    policy, pre, post = load_smolvla(path, device)
    extra = Path(path) / "vlalens.json"
    state_keys = read_json(extra, "vlalens.json").get("state_keys") if extra.exists() else None
    model = HookedVLA(policy, pre, post, name=name, device=device, state_keys=state_keys)
    model.info.weights_file = weights_file(path)
    return model


def _load_embedded(path: str | None, device: str, name: str):
    """The embedded SmolVLA-135 assembled from an expert dir (default: assets/embedded) and SmolLM2."""
    from core.models.embedded.build import materialize

    return _load_smolvla(str(materialize(asset_dir=Path(path)) if path else materialize()), device, name)


register_model("llama_vla", lambda root: (root / "llama_vla.json").exists(), _load_llama_vla)
register_model("embedded", is_expert_dir, _load_embedded)
register_model("smolvla", _is_smolvla, _load_smolvla)


def checkpoint_kind(name_or_dir: str) -> tuple[str, str]:
    """(a registered adapter's kind | "hub", path or hub id) for a model argument, or LoadError."""
    from core.files import HUB_ID, LoadError, existing_dir, read_json
    from core.models.llama_vla.load import MARKER

    p = Path(name_or_dir).expanduser()
    if not p.exists() and HUB_ID.fullmatch(name_or_dir) and not name_or_dir.startswith((".", "~")):
        return "hub", name_or_dir
    root = existing_dir(name_or_dir)
    for adapter in _ADAPTERS.values():
        if adapter.detect(root):
            return adapter.kind, str(root)
    if not (root / "config.json").exists():
        raise LoadError(f"{root}: not a checkpoint (no config.json of a LeRobot SmolVLA, no {MARKER} of a LlamaVLA)")
    cfg = read_json(root / "config.json", "config")
    if cfg.get("model_type") in ("magma", "openvla", "llama"):
        raise LoadError(f"{root}: a {cfg['model_type']} checkpoint in Hugging Face layout, not yet a LlamaVLA dir: "
                        f"add {MARKER} (action bins and stats; see core/models/llama_vla/load.py)")
    raise LoadError(f"{root}: not a checkpoint this tool reads (config.json type={cfg.get('type')!r}, "
                    f"model_type={cfg.get('model_type')!r})")


def load_model(name_or_dir: str | None = None, device: str | None = None):
    from core.models.smolvla.load import default_device

    device = device or default_device()
    if name_or_dir in (None, "", EMBEDDED):
        return _load_embedded(None, device, EMBEDDED)
    kind, path = checkpoint_kind(str(name_or_dir))
    load = _load_smolvla if kind == "hub" else _ADAPTERS[kind].load  # a hub id is a LeRobot SmolVLA
    return load(path, device, str(name_or_dir))
