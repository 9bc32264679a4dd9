"""LlamaVLA: a generic Magma/OpenVLA-style policy around any transformers LLaMA decoder.

    image --ConvStem--> n_img tokens --+
    instruction --tokenizer--> tokens --+--> LLaMA decoder --> logits at action_dim query tokens
                                                               restricted to the last n_bins vocab ids
                                                               --> bin centres in [-1, 1]
Magma/OpenVLA decode the action tokens one by one; we read all of them from one pass over
`action_dim` appended query tokens (parallel decoding) so that, as in HookedVLA, VLM hooks fire once
per action. Weights are whatever the LLaMA carries (a real checkpoint or a tiny random config).
"""

from __future__ import annotations

import warnings
from collections import defaultdict

import numpy as np
import torch
from torch import nn

from core.models.hooked import KINDS, HookContext, HookRegistry, ModelInfo, parse_hook_name, run_hooks


class ConvStem(nn.Module):
    """A small ConvNeXt-like stem (patchify conv + depthwise conv) -> [B, n_patches, d_model]."""

    def __init__(self, d_model: int, patch: int = 16, width: int = 64):
        super().__init__()
        self.patchify = nn.Conv2d(3, width, patch, stride=patch)
        self.dw = nn.Conv2d(width, width, 7, padding=3, groups=width)
        self.proj = nn.Linear(width, d_model)

    def forward(self, img: torch.Tensor) -> torch.Tensor:
        x = self.patchify(img)
        x = x + self.dw(x)
        return self.proj(x.flatten(2).transpose(1, 2))


class LlamaVLA(HookRegistry):
    def __init__(self, lm, tokenizer=None, vision: nn.Module | None = None, image_size: int = 64,
                 action_dim: int = 7, n_bins: int = 256, name: str = "llama_vla"):
        self.lm = lm.eval()
        cfg = lm.config
        self.tokenizer = tokenizer
        self.vision = (vision or ConvStem(cfg.hidden_size)).eval()
        self.image_size, self.n_bins = image_size, min(n_bins, cfg.vocab_size)
        self.layers = list(lm.model.layers)
        self.control_step: int | None = None
        self._hooks: dict[str, list] = defaultdict(list)
        self._pad_mask: torch.Tensor | None = None
        self.info = ModelInfo(name=name, n_vlm_layers=len(self.layers), n_expert_layers=0, d_model=cfg.hidden_size,
                              d_mlp=cfg.intermediate_size, d_expert=0, d_expert_mlp=0, vocab_size=cfg.vocab_size,
                              chunk_size=1, n_action_steps=1, cameras=("observation.images.image",), state_dim=0,
                              action_dim=action_dim)
        self._install()

    # ----- hooks (same contract as HookedVLA) --------------------------------------------------
    def hook_names(self) -> list[str]:
        return [f"vlm.L{l}.{k}" for l in range(len(self.layers)) for k in KINDS]

    def check_layer(self, module: str, layer: int) -> None:
        if module != "vlm":
            raise ValueError(f"module {module!r}: a LlamaVLA has only 'vlm' layers")
        if not 0 <= int(layer) < len(self.layers):
            raise IndexError(f"vlm layer {layer} out of range: valid layers are 0..{len(self.layers) - 1}")

    def check_hook(self, name: str, editing: bool = True):
        module, layer, kind = parse_hook_name(name)
        self.check_layer(module, layer)
        return module, layer, kind

    def _run(self, name: str, act: torch.Tensor):
        fns = self._hooks.get(name)
        if not fns:
            return None
        _, layer, kind = parse_hook_name(name)
        ctx = HookContext(name, "vlm", layer, kind, self.control_step, self._pad_mask)
        return run_hooks(fns, act, ctx)

    def _install(self) -> None:
        for l, layer in enumerate(self.layers):
            pre, act, post = (f"vlm.L{l}.{k}" for k in KINDS)

            def resid_pre(mod, args, kwargs, name=pre):
                h = args[0] if args else kwargs["hidden_states"]
                new = self._run(name, h)
                if new is None:
                    return None
                return ((new, *args[1:]), kwargs) if args else (args, {**kwargs, "hidden_states": new})

            def mlp_act(mod, args, name=act):
                new = self._run(name, args[0])
                return None if new is None else (new, *args[1:])

            def resid_post(mod, args, output, name=post):
                h = output[0] if isinstance(output, tuple) else output
                new = self._run(name, h)
                if new is None:
                    return None
                return (new, *output[1:]) if isinstance(output, tuple) else new

            layer.register_forward_pre_hook(resid_pre, with_kwargs=True)
            layer.mlp.down_proj.register_forward_pre_hook(mlp_act)
            layer.register_forward_hook(resid_post)

    # ----- acting ------------------------------------------------------------------------------
    def _tokens(self, text: str) -> list[int]:
        if self.tokenizer is not None:
            return self.tokenizer(text, add_special_tokens=False)["input_ids"]
        vocab = self.info.vocab_size - self.n_bins - self.info.action_dim  # below the query ids and action bins
        return [b % vocab for b in text.encode()]

    def _embed(self, obs: dict) -> torch.Tensor:
        img = torch.as_tensor(obs["observation.images.image"]).float()
        img = img[None] if img.ndim == 3 else img
        img = nn.functional.interpolate(img, size=(self.image_size, self.image_size), mode="bilinear", align_corners=False)
        emb = self.lm.model.embed_tokens
        text = torch.tensor([self._tokens(obs["task"])])
        # One query token id per action dimension, just below the action-bin ids.
        query = (self.info.vocab_size - self.n_bins - 1 - torch.arange(self.info.action_dim))[None]
        return torch.cat([self.vision(img), emb(text), emb(query)], dim=1)

    @torch.no_grad()
    def _forward(self, obs: dict, step: int | None):
        self.control_step = step
        x = self._embed(obs)
        self._pad_mask = torch.ones(x.shape[:2], dtype=torch.bool)
        return self.lm(inputs_embeds=x).logits

    def run_prefix(self, obs: dict, step: int | None = None) -> None:
        self._forward(obs, step)

    def select_action(self, obs: dict, step: int | None = None) -> np.ndarray:
        logits = self._forward(obs, step)[0, -self.info.action_dim:, -self.n_bins:]
        bins = logits.argmax(-1).float()
        return (bins / (self.n_bins - 1) * 2 - 1).numpy().astype(np.float64)

    def reset(self) -> None:
        self.control_step = None

    def example_observation(self, task: str = "pick up the object and place it in the basket", seed: int = 0) -> dict:
        g = torch.Generator().manual_seed(seed)
        return {"task": task, "observation.images.image": torch.rand(3, self.image_size, self.image_size, generator=g)}


def tiny_llama_vla(hidden: int = 64, layers: int = 4, vocab: int = 512, seed: int = 0) -> LlamaVLA:
    """A random tiny LLaMA VLA for tests (no weights needed)."""
    from transformers import LlamaConfig, LlamaForCausalLM

    torch.manual_seed(seed)
    cfg = LlamaConfig(hidden_size=hidden, intermediate_size=2 * hidden, num_hidden_layers=layers, num_attention_heads=4,
                      num_key_value_heads=2, vocab_size=vocab, max_position_embeddings=256)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        lm = LlamaForCausalLM(cfg)
    return LlamaVLA(lm, image_size=32, name="tiny-llama-vla")
