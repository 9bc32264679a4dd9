"""SmolVLA-135: LeRobot's SmolVLAPolicy whose VLM text model is the real SmolLM2-135M-Instruct.

The vision tower is small and randomly initialised (frozen, fixed seed): no SmolVLM/SigLIP weights
exist offline. All 30 text layers are kept (SmolLM2's semantic neurons sit in layers 18-29). The
trained parts (action expert, state/action projections, and the random vision tower for exactness)
ship in assets/embedded/; `materialize()` assembles them with SmolLM2 into an ordinary LeRobot
checkpoint directory in the cache, which then loads through the same code path as a hub checkpoint.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sys
from pathlib import Path

import torch

from core.models.embedded.smollm2 import smollm2_dir
from core.paths import ASSETS, cache_dir, exclusive

ASSET_DIR = ASSETS / "embedded"
SPECIAL_TOKENS = {
    "fake_image_token": "<fake_token_around_image>",
    "image_token": "<image>",
    "global_image_token": "<global-img>",
    "end_of_utterance_token": "<end_of_utterance>",
}

# Latency-driven choices (benchmarks/bench_models.py): one 128x128 camera -> 16 image tokens, expert
# width 1/6 (hidden 96: the time embedding needs an even width, the checkpoint must stay under 25 MB),
# 16-action chunks of which 8 are executed before replanning (executing all 16 closed the gripper
# ~4 cm above the can: 4/10 vs 10/10 on the same ten init states), 5 denoising steps. The expert
# keeps one layer per VLM layer: lerobot 0.4.4 crashes in denoising when an expert layer is missing
# (get_model_layers gives None and forward_attn_layer concatenates an empty list).
DEFAULT_POLICY = dict(
    chunk_size=16,
    n_action_steps=8,
    num_steps=5,
    expert_width_multiplier=0.16667,
    num_vlm_layers=30,
    resize_imgs_with_padding=(128, 128),
    tokenizer_max_length=48,
)
IMAGE_SIZE = 128
STATE_DIM = 8
ACTION_DIM = 7


TINY_VISION = dict(hidden_size=192, intermediate_size=768, num_hidden_layers=2, num_attention_heads=3,
                   image_size=IMAGE_SIZE, patch_size=16)


def build_vlm_dir(out: Path, text_overrides: dict | None = None, vision: dict | None = None) -> Path:
    """A SmolVLM config + processor directory whose text config is SmolLM2-135M's (or a variant of it:
    tests build small real-architecture models with `text_overrides`)."""
    from transformers import (
        AutoConfig,
        PreTrainedTokenizerFast,
        SmolVLMConfig,
        SmolVLMImageProcessor,
        SmolVLMProcessor,
        SmolVLMVideoProcessor,
    )

    if (out / "config.json").exists() and (out / "tokenizer.json").exists():
        return out
    src = smollm2_dir()
    text_cfg = AutoConfig.from_pretrained(src).to_dict()
    base = PreTrainedTokenizerFast.from_pretrained(src)
    tok = PreTrainedTokenizerFast(
        tokenizer_object=base.backend_tokenizer,
        bos_token="<|im_start|>",
        eos_token="<|im_end|>",
        pad_token="<|im_end|>",
        unk_token="<|endoftext|>",
        additional_special_tokens=list(SPECIAL_TOKENS.values()),
        extra_special_tokens=SPECIAL_TOKENS,
    )
    tok.add_bos_token = False
    text_cfg.update(text_overrides or {})
    text_cfg["vocab_size"] = len(tok)
    cfg = SmolVLMConfig(
        text_config=text_cfg,
        vision_config=vision or TINY_VISION,
        scale_factor=2,
        image_token_id=tok.convert_tokens_to_ids("<image>"),
        tie_word_embeddings=False,
    )
    tmp = out.with_suffix(".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    cfg.save_pretrained(tmp)
    size = (vision or TINY_VISION)["image_size"]
    img = SmolVLMImageProcessor(size={"longest_edge": size}, max_image_size={"longest_edge": size},
                                do_image_splitting=False)
    SmolVLMProcessor(image_processor=img, tokenizer=tok, video_processor=SmolVLMVideoProcessor(),
                     image_seq_len=16).save_pretrained(tmp)
    shutil.rmtree(out, ignore_errors=True)
    tmp.rename(out)
    return out


def policy_config(vlm_dir: Path, state_dim: int = STATE_DIM, cameras=("image",), **overrides):
    """`cameras`: LeRobot's LIBERO camera keys the policy reads ("image" the agent view, "image2" the wrist)."""
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.smolvla.configuration_smolvla import SmolVLAConfig

    kw = {**DEFAULT_POLICY, **overrides}
    image = PolicyFeature(FeatureType.VISUAL, (3, IMAGE_SIZE, IMAGE_SIZE))
    return SmolVLAConfig(
        vlm_model_name=str(vlm_dir),
        load_vlm_weights=False,
        device="cpu",
        input_features={
            **{f"observation.images.{c}": image for c in cameras},
            "observation.state": PolicyFeature(FeatureType.STATE, (state_dim,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (ACTION_DIM,))},
        **kw,
    )


def load_smollm2_into(policy) -> None:
    """Copy the real SmolLM2 weights into the policy's VLM text model (and its LM head)."""
    from safetensors.torch import load_file

    sd = load_file(str(smollm2_dir() / "model.safetensors"))
    vlm = policy.model.vlm_with_expert.vlm
    text = vlm.model.text_model
    emb = sd.pop("model.embed_tokens.weight")
    sd.pop("lm_head.weight", None)
    text_sd = {k.removeprefix("model."): v for k, v in sd.items() if k.startswith("model.")}
    with torch.no_grad():
        text.embed_tokens.weight[: emb.shape[0]] = emb
        # Rows of the added special tokens: small, like the rest of the table, never all-zero.
        g = torch.Generator().manual_seed(0)
        extra = text.embed_tokens.weight.shape[0] - emb.shape[0]
        text.embed_tokens.weight[emb.shape[0]:] = torch.randn(extra, emb.shape[1], generator=g) * emb.std()
        vlm.lm_head.weight.copy_(text.embed_tokens.weight)  # SmolLM2 ties its head to the embeddings
    missing, unexpected = text.load_state_dict({**text_sd, "embed_tokens.weight": text.embed_tokens.weight},
                                               strict=False)
    if missing or unexpected:
        raise RuntimeError(f"SmolLM2 weights do not fit the VLM text model: missing {missing}, unexpected {unexpected}")


def trainable_state(policy) -> dict[str, torch.Tensor]:
    """What the embedded checkpoint ships: everything but the SmolLM2 text model and LM head."""
    return {k: v for k, v in policy.state_dict().items()
            if ".vlm.model.text_model." not in k and not k.endswith("vlm.lm_head.weight")}


def _asset_hash(asset_dir: Path = ASSET_DIR) -> str:
    h = hashlib.sha256()
    for p in sorted(asset_dir.glob("*")) if asset_dir.exists() else []:
        if p.is_file():
            h.update(p.name.encode())
            h.update(p.read_bytes())
    h.update(json.dumps(DEFAULT_POLICY, sort_keys=True, default=str).encode())
    return h.hexdigest()[:12]


def build_policy(state_dim: int = STATE_DIM, seed: int = 0, **overrides):
    """A fresh SmolVLA-135 (expert and vision tower random with `seed`), SmolLM2 weights loaded."""
    from lerobot.policies.smolvla.modeling_smolvla import SmolVLAPolicy

    from core.models.smolvla.load import notes_to_stderr

    vlm_dir = build_vlm_dir(cache_dir() / "smolvlm-135-config")
    torch.manual_seed(seed)
    with notes_to_stderr():
        policy = SmolVLAPolicy(policy_config(vlm_dir, state_dim, **overrides))
    load_smollm2_into(policy)
    return policy.eval()


def materialize(verbose: bool = True, asset_dir: Path = ASSET_DIR) -> Path:
    """The embedded default (or another `vlalens train-embedded --out` dir) as a LeRobot checkpoint dir
    (config, weights, processors), built once per content hash."""
    asset_dir = Path(asset_dir)
    out = cache_dir() / f"embedded-{_asset_hash(asset_dir)}"
    if (out / "model.safetensors").exists():
        return out
    with exclusive(out.with_name(out.name + ".lock")):
        if not (out / "model.safetensors").exists():  # another process may have built it meanwhile
            _assemble(out, verbose, asset_dir)
    return out


def _assemble(out: Path, verbose: bool, asset_dir: Path) -> None:
    from lerobot.policies.factory import make_pre_post_processors
    from safetensors.torch import load_file

    meta = json.loads((asset_dir / "meta.json").read_text()) if (asset_dir / "meta.json").exists() else {}
    if verbose:
        print(f"[vlalens] assembling the embedded SmolVLA-135 in {out} (once)", file=sys.stderr, flush=True)
    policy = build_policy(state_dim=meta.get("state_dim", STATE_DIM), **meta.get("policy", {}))
    stats = None
    weights = asset_dir / "expert.safetensors"
    if weights.exists():
        shipped = load_file(str(weights))
        missing = set(trainable_state(policy)) - set(shipped)
        if missing:
            raise RuntimeError(f"{weights} lacks {sorted(missing)[:5]}…; rebuild it with `vlalens train-embedded`")
        policy.load_state_dict({k: v.float() for k, v in shipped.items()}, strict=False)
        stats = meta_stats(meta)
    elif verbose:
        print("[vlalens] no trained expert in assets/embedded: the action expert is random", file=sys.stderr, flush=True)
    pre, post = make_pre_post_processors(policy.config, dataset_stats=stats)
    tmp = out.with_suffix(".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    policy.save_pretrained(tmp)
    pre.save_pretrained(tmp)
    post.save_pretrained(tmp)
    # How to build observation.state from a sim observation (see HookedVLA.prepare).
    (tmp / "vlalens.json").write_text(json.dumps({"state_keys": meta.get("state_keys", ["observation.state"]),
                                                  "task": {k: meta[k] for k in ("suite", "task") if k in meta}}))
    shutil.rmtree(out, ignore_errors=True)
    tmp.rename(out)


def meta_stats(meta: dict) -> dict:
    """The normalisation statistics a checkpoint's meta.json records ({} when none), as tensors."""
    return {k: {s: torch.tensor(v) for s, v in d.items()} for k, d in meta.get("stats", {}).items()}
