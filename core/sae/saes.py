"""Finding, loading and checking SAEs (SAE Lens format: a dir with cfg.json + sae_weights.safetensors).

An SAE is attached to a hook point by the `hook_name` in its metadata (e.g. `vlm.L16.resid_post`);
`load_sae(None, layer=16)` picks the default SAE shipped under assets/sae/ for that layer.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import torch

from core.files import LoadError, check_safetensors, first_line, hub_error, read_json
from core.models.hooks import hook_name
from core.paths import ASSETS as _ASSETS, allowed_path, cache_dir

ASSETS = _ASSETS / "sae"
DEFAULT_SAE = "smolvla135-L16-topk4096"


def user_dir() -> Path:
    """Where user-trained SAEs and vectors go (outside the repo, so runs don't dirty the tree). Not created
    here: looking an SAE up writes nothing; the savers make their own dirs."""
    return cache_dir() / "sae"


WEIGHTS = "sae_weights.safetensors"


def _cfg(path: Path) -> dict:
    """cfg.json of an SAE dir, checked: LoadError naming the file when it is corrupt or lacks d_in/d_sae."""
    cfg = read_json(path / "cfg.json", "SAE config")
    for key in ("d_in", "d_sae"):
        if not isinstance(cfg.get(key), int) or cfg[key] < 1:
            raise LoadError(f"corrupt SAE config {path / 'cfg.json'}: {key}={cfg.get(key)!r}, expected an int >= 1")
    return cfg


def canonical_hook(name: str) -> str:
    """Our hook name for an SAE Lens / TransformerLens one: blocks.{l}.hook_resid_post -> vlm.L{l}.resid_post
    (what pretrained LLaMA SAEs record; in a LLaMA-decoder VLA that is the output of model.layers.{l})."""
    m = re.fullmatch(r"blocks\.(\d+)\.hook_(resid_pre|resid_post)", name or "")
    return hook_name("vlm", int(m.group(1)), m.group(2)) if m else (name or "")


def hook_name_of(cfg_or_sae) -> str:
    """The hook point an SAE was trained on, in our names ('' if its metadata does not say)."""
    cfg = cfg_or_sae if isinstance(cfg_or_sae, dict) else cfg_or_sae.cfg.to_dict()
    return canonical_hook((cfg.get("metadata") or {}).get("hook_name") or "")


def list_saes() -> list[dict]:
    """Every SAE dir under assets/sae and the user dir: name, path, hook_name, d_in, d_sae."""
    out = []
    for root in (ASSETS, user_dir()):
        if not root.is_dir():
            continue
        for d in sorted(root.iterdir()):
            if (d / "cfg.json").exists():
                try:
                    c = _cfg(d)
                except LoadError as e:  # one bad dir must not hide the others
                    warnings.warn(f"skipped: {e}", stacklevel=2)
                    continue
                out.append(dict(name=d.name, path=str(d), hook_name=hook_name_of(c), d_in=c["d_in"], d_sae=c["d_sae"]))
    return out


def resolve_sae_dir(name_or_dir: str | None = None, layer: int | None = None) -> Path:
    """A dir path, an SAE name under assets/sae or the user dir, or (None) the default for `layer`."""
    if name_or_dir:
        p = Path(name_or_dir)
        for cand in (p, ASSETS / name_or_dir, user_dir() / name_or_dir):
            if (cand / "cfg.json").exists():
                return allowed_path(cand, "SAE dir")  # a remote dashboard reads only assets and the cache
        raise FileNotFoundError(
            f"SAE {name_or_dir!r} not found (looked for cfg.json in it, in {ASSETS} and {user_dir()}); "
            f"known: {[s['name'] for s in list_saes()]}"
        )
    saes = list_saes()
    if layer is not None:
        for want in (hook_name("vlm", layer, "resid_post"), hook_name("vlm", layer, "resid_pre")):
            hits = [s for s in saes if s["hook_name"] == want]
            if hits:
                # Prefer the shipped default, then any shipped one, then user-trained ones: an SAE trained
                # into the cache must not silently replace what every README figure was measured with.
                hits.sort(key=lambda s: (Path(s["path"]).parent != ASSETS, s["name"] != DEFAULT_SAE, s["path"]))
                return Path(hits[0]["path"])
        have = sorted({s["hook_name"] for s in saes})
        raise FileNotFoundError(
            f"no SAE for layer {layer}: known SAEs attach to {have}; train one with "
            f"`vlalens sae train --layer {layer}` or pass sae=DIR"
        )
    if (ASSETS / DEFAULT_SAE / "cfg.json").exists():
        return ASSETS / DEFAULT_SAE
    raise FileNotFoundError(f"default SAE {DEFAULT_SAE!r} missing under {ASSETS}; rebuild it (see assets/sae/README.md)")


def load_sae(name_or_dir: str | None = None, layer: int | None = None, device: str = "cpu"):
    """An inference SAE from disk (`SAE.load_from_disk`); `hub:RELEASE:SAE_ID` loads from SAE Lens' hub."""
    from sae_lens import SAE

    if name_or_dir and name_or_dir.startswith("hub:"):
        _, release, sae_id = name_or_dir.split(":", 2)
        return load_pretrained(release, sae_id, device)
    from core.progress import report

    path = resolve_sae_dir(name_or_dir, layer)
    _cfg(path)
    check_safetensors(path / WEIGHTS, "SAE weights file")
    report(f"loading the SAE {path.name}", 0, 1)
    try:
        sae = SAE.load_from_disk(str(path), device=device)
    except (KeyError, ValueError, TypeError, RuntimeError) as e:  # cfg.json and weights that do not fit SAE Lens
        raise LoadError(f"corrupt SAE dir {path}: {first_line(e)}") from None
    sae.eval()
    sae.source = str(path)  # remembered for vector metadata
    return sae


def load_pretrained(release: str, sae_id: str, device: str = "cpu"):
    """SAE Lens' pretrained registry (needs the HF hub; not reachable on offline machines)."""
    from sae_lens import SAE

    try:
        sae = SAE.from_pretrained(release, sae_id, device=device)
    except Exception as e:
        err = hub_error(f"{release}/{sae_id}", e)
        if err is None:
            raise
        raise err from None
    sae.eval()
    sae.source = f"hub:{release}:{sae_id}"
    return sae


def save_sae(sae, path: str | Path, dtype: str | None = None, **metadata) -> Path:
    """Save in SAE Lens format; `dtype='float16'` halves the file (cfg.json records it)."""
    path = Path(path)
    for k, v in metadata.items():
        setattr(sae.cfg.metadata, k, v)
    if dtype:
        sae = sae.to(dtype=getattr(torch, dtype))
        sae.cfg.dtype = dtype
    sae.save_model(path)
    return path


def check_width(sae, d_model: int, where: str = "") -> None:
    """A clear error when an SAE does not fit the model it is attached to."""
    if sae.cfg.d_in != d_model:
        src = getattr(sae, "source", "SAE")
        raise ValueError(
            f"{src}: SAE d_in={sae.cfg.d_in} does not match the model's hidden size d_model={d_model}"
            + (f" at {where}" if where else "")
        )


def feature_range_check(sae, features) -> None:
    bad = [f for f in features if not 0 <= int(f) < sae.cfg.d_sae]
    if bad:
        raise IndexError(f"SAE feature(s) {bad} out of range: valid indices are 0..{sae.cfg.d_sae - 1}")
