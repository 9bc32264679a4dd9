"""LlamaVLA: a Magma/OpenVLA-style policy around a transformers LLaMA decoder — the model family of
seed A (the SAE latent steering study of a Magma-style VLA: ConvNeXt vision encoder + LLaMA-3 decoder
emitting action tokens; see core/__init__.py).

    image --vision--> n_img tokens --+
    prompt --tokenizer--> tokens ----+--> LLaMA decoder --> 7 action tokens, greedy, one at a time
                                                            --> ActionBins --> 7-D action

As OpenVLA and Magma do, the action is decoded autoregressively with the KV cache, one token per
dimension, the argmax restricted to the action token ids. VLM hook points fire once per decoding pass:
the prefix pass (all tokens; `ctx.pad_mask` marks the valid ones) and then one pass per further action
token (one token each). The layout is [image tokens][left padding][prompt tokens], so every row's last
token is the last position. There are no expert layers, and every layer's output reaches the actions.
"""

from __future__ import annotations

import warnings

import numpy as np
import torch
from torch import nn

from core.models.hooks import HookRegistry, ModelInfo, parse_hook_name
from core.models.llama_vla.actions import ActionBins
from core.models.weights import LanguageWeights, from_causal_lm

CAMERA = "observation.images.image"
# OpenVLA's prompt; Magma's SimplerEnv agent asks the same question.
PROMPT = "In: What action should the robot take to {task}?\nOut:"


class ConvStem(nn.Module):
    """A small ConvNeXt-like stem (patchify conv + depthwise conv) -> [B, n_patches, d_model]; stands in
    for Magma's ConvNeXt tower (pass any module with the same in/out shapes as `vision`)."""

    def __init__(self, d_model: int, patch: int = 16, width: int = 64):
        super().__init__()
        self.patch, self.width = patch, width
        self.patchify = nn.Conv2d(3, width, patch, stride=patch)
        self.dw = nn.Conv2d(width, width, 7, padding=3, groups=width)
        self.proj = nn.Linear(width, d_model)

    def forward(self, img: torch.Tensor) -> torch.Tensor:
        x = self.patchify(img)
        x = x + self.dw(x)
        return self.proj(x.flatten(2).transpose(1, 2))


class LlamaVLA(HookRegistry):
    """A LLaMA decoder VLA with HookedVLA's hook points (`vlm.L{l}.resid_pre|mlp.act|resid_post`): resid_pre
    is the decoder layer's input (so the skip path sees an edit), mlp.act the input of down_proj,
    resid_post the layer's output — SAE Lens' `blocks.{l}.hook_resid_post`."""

    def __init__(self, lm, tokenizer, bins: ActionBins, vision: nn.Module | None = None, image_size: int = 224,
                 camera: str = CAMERA, prompt: str = PROMPT, name: str = "llama_vla", device: str = "cpu"):
        cfg = lm.config
        if bins.vocab_size > cfg.vocab_size:
            raise ValueError(f"action bins use token ids below {bins.vocab_size}, the LM has {cfg.vocab_size}")
        self.device = device
        self.lm = lm.to(device).eval()
        self.tokenizer = tokenizer
        self.bins = bins
        self.vision = (vision or ConvStem(cfg.hidden_size)).to(device).eval()
        self.image_size, self.camera, self.prompt = image_size, camera, prompt
        self.state_keys: list[str] = []  # reads no robot state, as OpenVLA and Magma
        self._init_hooks({"vlm": list(lm.model.layers)})
        self.info = ModelInfo(name=name, n_vlm_layers=len(self._layers["vlm"]), n_expert_layers=0,
                              d_model=cfg.hidden_size, d_mlp=cfg.intermediate_size, d_expert=0, d_expert_mlp=0,
                              vocab_size=cfg.vocab_size, chunk_size=1, n_action_steps=1, cameras=(camera,),
                              state_dim=0, action_dim=bins.action_dim, image_size=image_size,
                              last_vlm_layer_inert=False)

    def _attach(self, name: str) -> list:
        _, l, kind = parse_hook_name(name)
        layer = self._layers["vlm"][l]
        if kind == "resid_pre":
            def resid_pre(mod, args, kwargs):
                h = args[0] if args else kwargs["hidden_states"]
                new = self._run(name, h)
                if new is None:
                    return None
                return ((new, *args[1:]), kwargs) if args else (args, {**kwargs, "hidden_states": new})
            return [layer.register_forward_pre_hook(resid_pre, with_kwargs=True)]
        if kind == "mlp.act":
            def mlp_act(mod, args):
                new = self._run(name, args[0])
                return None if new is None else (new, *args[1:])
            return [layer.mlp.down_proj.register_forward_pre_hook(mlp_act)]

        def resid_post(mod, args, kwargs, output):
            h = output[0] if isinstance(output, tuple) else output
            new = self._run(name, h)
            if new is None:
                return None
            return (new, *output[1:]) if isinstance(output, tuple) else new
        return [layer.register_forward_hook(resid_post, with_kwargs=True)]

    # ----- inputs ------------------------------------------------------------------------------
    def prepare(self, obs: dict) -> dict:
        """Camera image resized to the model's size, prompt tokens left-padded: {pixel_values, input_ids,
        attention_mask}, batched."""
        if self.camera not in obs:
            raise KeyError(f"this model reads {self.camera!r}; the observation has {sorted(obs)}")
        img = torch.as_tensor(obs[self.camera]).float()
        img = img[None] if img.ndim == 3 else img
        if tuple(img.shape[-2:]) != (self.image_size, self.image_size):
            img = nn.functional.interpolate(img, size=(self.image_size, self.image_size), mode="bilinear",
                                            align_corners=False)
        tasks = [obs["task"]] if isinstance(obs["task"], str) else list(obs["task"])
        if len(tasks) != img.shape[0]:
            raise ValueError(f"{len(tasks)} task strings for {img.shape[0]} images")
        rows = [self.tokenizer(self.prompt.format(task=t))["input_ids"] for t in tasks]
        n = max(len(r) for r in rows)
        ids = torch.zeros(len(rows), n, dtype=torch.long)
        mask = torch.zeros(len(rows), n, dtype=torch.bool)
        for i, r in enumerate(rows):
            ids[i, n - len(r):] = torch.tensor(r)
            mask[i, n - len(r):] = True
        return {"pixel_values": img.to(self.device), "input_ids": ids.to(self.device),
                "attention_mask": mask.to(self.device)}

    def _prefix(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        img = self.vision(batch["pixel_values"])
        text = self.lm.get_input_embeddings()(batch["input_ids"])
        mask = torch.cat([torch.ones(img.shape[:2], dtype=torch.bool, device=img.device), batch["attention_mask"]], 1)
        n = img.shape[1]
        self._text_ids = batch["input_ids"]
        self._layout = dict(image=slice(0, n), text=slice(n, mask.shape[1]), state=slice(mask.shape[1], mask.shape[1]))
        return torch.cat([img.to(text.dtype), text], 1), mask

    # ----- acting ------------------------------------------------------------------------------
    def _decode(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """[B, action_dim] action token ids, greedy over the action tokens with the KV cache, and
        [B, action_dim] the expected normalised bin centre under the softmax over the action tokens at
        each decoding pass (action_chunk's differentiable surrogate)."""
        x, mask = self._prefix(batch)
        pos = (mask.long().cumsum(1) - 1).clamp(min=0)
        lo, hi = self.bins.token_range
        centres = torch.as_tensor(self.bins.normalized(np.arange(lo, hi)), dtype=torch.float32, device=x.device)
        self._pad_mask = mask
        out = self.lm(inputs_embeds=x, attention_mask=mask.long(), position_ids=pos, use_cache=True, logits_to_keep=1)
        ids, expected = [], []
        for d in range(self.info.action_dim):
            logits = out.logits[:, -1, lo:hi]
            tok = logits.argmax(-1) + lo
            ids.append(tok)
            expected.append(logits.float().softmax(-1) @ centres)
            if d + 1 == self.info.action_dim:
                break
            mask = torch.cat([mask, torch.ones_like(mask[:, :1])], 1)
            pos = pos[:, -1:] + 1
            self._pad_mask = torch.ones_like(mask[:, :1])  # this pass holds one (valid) token per row
            out = self.lm(input_ids=tok[:, None], attention_mask=mask.long(), position_ids=pos,
                          past_key_values=out.past_key_values, use_cache=True, logits_to_keep=1)
        return torch.stack(ids, 1), torch.stack(expected, 1)

    @torch.no_grad()
    def predict_chunk(self, obs: dict, step: int | None = None, noise: torch.Tensor | None = None) -> np.ndarray:
        """[1, action_dim]: a chunk of one action. `noise` is ignored (greedy decoding is deterministic)."""
        self.control_step = step
        ids, _ = self._decode(self.prepare(obs))
        chunk = self.bins.decode(ids.cpu().numpy())[:, None]  # [B, 1, action_dim]
        return chunk[0] if len(chunk) == 1 else chunk

    def action_chunk(self, obs: dict, noise: torch.Tensor | None = None) -> torch.Tensor:
        """[1, action_dim], differentiable: a surrogate of predict_chunk's argmax over the action-token bins,
        the *expected* bin centre under the softmax over the action tokens at each decoding pass (the
        greedy tokens are fed on, as predict_chunk does), un-normalised like ActionBins.decode. It is near
        predict_chunk's action where the softmax is peaked and moves smoothly where the argmax jumps.
        `noise` is ignored."""
        _, expected = self._decode(self.prepare(obs))
        return self.bins.decode_expected(expected[:1])
    def select_action(self, obs: dict, step: int | None = None, noise: torch.Tensor | None = None) -> np.ndarray:
        return self.predict_chunk(obs, step, noise)[0]

    def needs_new_chunk(self) -> bool:
        return True  # every action is decoded from a fresh observation

    @torch.no_grad()
    def run_prefix(self, obs: dict, step: int | None = None) -> None:
        """Only the prefix pass through the decoder (no action tokens): the residual stream of the inputs."""
        self.control_step = step
        x, mask = self._prefix(self.prepare(obs))
        self._pad_mask = mask
        self.lm.model(inputs_embeds=x, attention_mask=mask.long(), position_ids=(mask.long().cumsum(1) - 1).clamp(min=0))

    def reset(self) -> None:
        self.control_step = None

    def text_tokens(self) -> list[str]:
        """The prompt's tokens at prefix_layout()["text"] in the last prefix pass (row 0, left padding
        included), as strings."""
        return [self.tokenizer.decode([int(i)]) for i in self._text_ids[0]]

    @torch.no_grad()
    def action_attention(self, obs: dict, noise: torch.Tensor | None = None) -> torch.Tensor:
        """[T_prefix]: the attention of the queries that emit the action tokens (the prefix pass's last
        position, then each further token) on each prefix token, mean over heads, layers and tokens. The
        decoder runs with eager attention for this call (the weights are not returned by SDPA)."""
        cfg = self.lm.config
        rows, handles = [], []

        def record(mod, args, output):
            rows.append(output[1][0, :, -1].float().mean(0))  # [heads, q, keys] -> the last query, head mean

        previous = cfg._attn_implementation
        cfg._attn_implementation = "eager"
        try:
            handles = [layer.self_attn.register_forward_hook(record) for layer in self._layers["vlm"]]
            self._decode(self.prepare(obs))
        finally:
            cfg._attn_implementation = previous
            for h in handles:
                h.remove()
        t = self._layout["text"].stop
        return torch.stack([r[:t] for r in rows]).mean(0)

    def example_observation(self, task: str = "pick up the object and place it in the basket", seed: int = 0) -> dict:
        """A valid synthetic observation (random image), for tests and prompt pairs."""
        g = torch.Generator().manual_seed(seed)
        return {"task": task, self.camera: torch.rand(3, self.image_size, self.image_size, generator=g)}

    # ----- weights -----------------------------------------------------------------------------
    def language_weights(self) -> LanguageWeights:
        return from_causal_lm(self.lm, self.tokenizer, name=self.info.name)


def byte_tokenizer():
    """A real byte-level tokenizer with no merges (ids 0..255 are the bytes): small enough for a tiny
    model, saved and reloaded with the usual transformers files."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast
    from transformers.models.gpt2.tokenization_gpt2 import bytes_to_unicode

    to_char = bytes_to_unicode()
    tok = Tokenizer(models.BPE(vocab={to_char[b]: b for b in range(256)}, merges=[]))
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    return PreTrainedTokenizerFast(tokenizer_object=tok)


def tiny_llama_vla(hidden: int = 64, layers: int = 4, vocab: int = 512, seed: int = 0, image_size: int = 32) -> LlamaVLA:
    """A random tiny LLaMA VLA for tests: byte tokens 0..255, action tokens the last 256 ids."""
    from transformers import LlamaConfig, LlamaForCausalLM

    torch.manual_seed(seed)
    cfg = LlamaConfig(hidden_size=hidden, intermediate_size=2 * hidden, num_hidden_layers=layers, num_attention_heads=4,
                      num_key_value_heads=2, vocab_size=vocab, max_position_embeddings=256)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        lm = LlamaForCausalLM(cfg)
    # Small deltas (0.02 of the LIBERO action range per step), so a random policy's rollout stays sane.
    bins = ActionBins.uniform(vocab, scale=0.02)
    return LlamaVLA(lm, byte_tokenizer(), bins, ConvStem(hidden, patch=16, width=32), image_size=image_size,
                    name="tiny-llama-vla")
