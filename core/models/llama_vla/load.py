"""LlamaVLA checkpoint directories: what `load_model(DIR)` reads when DIR holds `llama_vla.json`.

    DIR/llama_vla.json          format, name, image_size, camera, prompt, vision {patch, width},
                                action_bins {vocab_size, n_bins, low, high, mask, gripper}
    DIR/config.json             the LLaMA decoder, transformers' own layout (LlamaForCausalLM
    DIR/model*.safetensors        .save_pretrained; sharded files with their index work too)
    DIR/tokenizer.json, ...     the tokenizer (AutoTokenizer)
    DIR/vision.safetensors      the ConvStem vision encoder

A real Magma-style checkpoint (seed A: Magma-8B = ConvNeXt tower + LLaMA-3-8B decoder; OpenVLA the
same scheme with a ViT) becomes such a directory without touching its decoder weights:
  1. its LLaMA decoder in transformers' layout — Magma-8B loads with `trust_remote_code` and
     `model.language_model.save_pretrained(DIR)`; `processor.tokenizer.save_pretrained(DIR)`;
  2. `llama_vla.json` with its action statistics — OpenVLA's `norm_stats[dataset]["action"]` q01/q99/mask
     become low/high/mask, vocab_size the tokenizer's (32000 for OpenVLA's LLaMA-2, not the padded
     32064), gripper "openvla_libero" for OpenVLA's LIBERO fine-tunes;
  3. the vision encoder: `vision.safetensors` holds a ConvStem. A real ConvNeXt/ViT tower is passed in
     Python instead — `LlamaVLA(lm, tokenizer, bins, vision=tower)` with any module mapping
     [B, 3, S, S] images in [0, 1] to [B, n_tokens, d_model] — since its code is not ours to rebuild.
Untested here against real Magma weights (none offline); the tiny checkpoint test covers the format.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

MARKER = "llama_vla.json"
FORMAT = "vlalens.llama_vla/1"


def save_llama_vla(model, path: str | Path) -> Path:
    """Write `model` (a LlamaVLA with a ConvStem) as a checkpoint directory that load_llama_vla reads."""
    from safetensors.torch import save_file

    from core.models.llama_vla.model import ConvStem

    if not isinstance(model.vision, ConvStem):
        raise ValueError(f"only a ConvStem vision encoder is saved; this model has {type(model.vision).__name__}")
    root = Path(path)
    root.mkdir(parents=True, exist_ok=True)
    model.lm.save_pretrained(root, safe_serialization=True)
    model.tokenizer.save_pretrained(root)
    save_file({k: v.detach().contiguous().cpu() for k, v in model.vision.state_dict().items()},
              str(root / "vision.safetensors"))
    meta = dict(format=FORMAT, name=model.info.name, image_size=model.image_size, camera=model.camera,
                prompt=model.prompt, vision=dict(patch=model.vision.patch, width=model.vision.width),
                action_bins=model.bins.to_json())
    (root / MARKER).write_text(json.dumps(meta, indent=1))
    return root


def load_llama_vla(path: str | Path, device: str = "cpu", name: str | None = None):
    """A LlamaVLA from a checkpoint directory; every file is checked first (core.files.LoadError)."""
    import torch
    from safetensors.torch import load_file
    from transformers import AutoTokenizer, LlamaForCausalLM

    from core.files import (LoadError, check_safetensors, check_weight_files, existing_dir, first_line, read_json,
                            shape_error)
    from core.models.llama_vla.actions import ActionBins
    from core.models.llama_vla.model import CAMERA, PROMPT, ConvStem, LlamaVLA

    root = existing_dir(path)
    meta = read_json(root / MARKER, MARKER)
    if meta.get("format") != FORMAT:
        raise LoadError(f"{root / MARKER}: format {meta.get('format')!r}, expected {FORMAT!r}")
    read_json(root / "config.json", "decoder config")
    check_weight_files(root)  # the decoder's shards and vision.safetensors
    try:
        bins = ActionBins.from_json(meta["action_bins"])
        vision_cfg, image_size = meta["vision"], int(meta["image_size"])
    except (KeyError, TypeError, ValueError) as e:
        raise LoadError(f"corrupt {root / MARKER}: {e}") from None
    if not (root / "tokenizer_config.json").exists():
        raise LoadError(f"{root}: no tokenizer (tokenizer_config.json)")
    check_safetensors(root / "vision.safetensors", "vision weights file", keys=("patchify.weight",))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            lm = LlamaForCausalLM.from_pretrained(root, local_files_only=True, dtype=torch.float32)
        except RuntimeError as e:
            err = shape_error(root / "model.safetensors", e)
            if err is None:
                raise
            raise err from None
        tokenizer = AutoTokenizer.from_pretrained(root, local_files_only=True)
    vision = ConvStem(lm.config.hidden_size, patch=int(vision_cfg["patch"]), width=int(vision_cfg["width"]))
    try:
        vision.load_state_dict(load_file(str(root / "vision.safetensors")))
    except RuntimeError as e:
        raise LoadError(f"corrupt vision weights file {root / 'vision.safetensors'}: {first_line(e)}") from None
    return LlamaVLA(lm, tokenizer, bins, vision, image_size=image_size, camera=meta.get("camera", CAMERA),
                    prompt=meta.get("prompt", PROMPT), name=name or meta.get("name") or root.name, device=device)
