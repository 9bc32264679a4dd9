"""HookedVLA: a LeRobot SmolVLA policy behind the model contract (core/models/hooks.py).

SmolVLA calls its layers' submodules by hand, so forward hooks on a layer never fire. We therefore
read resid_pre at `input_layernorm` (a pre-hook that edits its input in place, so the skip path
sees the edit too), mlp.act at a `down_proj` pre-hook, and resid_post as `resid_mid + mlp(...)`
at an `mlp` forward hook. VLM points fire once per new action chunk (the prefix pass); expert points
once per denoising step. The last VLM layer's output never reaches the actions: the expert reads
each layer's K/V, computed from that layer's *input*.
"""

from __future__ import annotations

import types
import warnings

import numpy as np
import torch

from core.models.hooks import HookRegistry, ModelInfo, parse_hook_name
from core.models.smolvla.denoise import install_fast_forward
from core.models.smolvla.reuse import install_cached_rope, reuse_prefix_projections
from core.models.weights import LanguageWeights


class HookedVLA(HookRegistry):
    """A LeRobot SmolVLA policy with its processors, named hook points and weight accessors."""

    def __init__(self, policy, preprocessor, postprocessor, name: str = "", device: str = "cpu",
                 state_keys: list[str] | None = None):
        self.policy = policy.eval()
        # LeRobot's select_action calls eval() on every control step: a walk over ~9,000 modules, ~9 ms of a
        # 10 ms queued action on a 2-core AMD EPYC. The policy is put in eval mode here once; later calls only
        # walk the modules if something switched it to training.
        policy.eval = types.MethodType(lambda p: p if not p.training else torch.nn.Module.eval(p), policy)
        # observation.state is these observation entries concatenated (the embedded policy also
        # reads observation.environment_state: privileged object positions).
        self.state_keys = list(state_keys or ["observation.state"])
        self.preprocessor = preprocessor
        self.postprocessor = postprocessor
        self.device = device
        self._resid_mid: dict[str, torch.Tensor] = {}
        wx = policy.model.vlm_with_expert
        self._init_hooks({"vlm": list(wx.get_vlm_model().text_model.layers), "expert": list(wx.lm_expert.layers)})
        cfg = policy.config
        tcfg = wx.config.text_config
        self.info = ModelInfo(
            name=name,
            n_vlm_layers=len(self._layers["vlm"]),
            n_expert_layers=len(self._layers["expert"]),
            d_model=tcfg.hidden_size,
            d_mlp=self._layers["vlm"][0].mlp.down_proj.in_features,
            d_expert=wx.expert_hidden_size,
            d_expert_mlp=self._layers["expert"][0].mlp.down_proj.in_features,
            vocab_size=wx.vlm.lm_head.weight.shape[0],
            chunk_size=cfg.chunk_size,
            n_action_steps=cfg.n_action_steps,
            cameras=tuple(k for k in cfg.image_features),
            state_dim=cfg.robot_state_feature.shape[0] if cfg.robot_state_feature else 0,
            action_dim=cfg.action_feature.shape[0],
            image_size=max((f.shape[-1] for f in cfg.image_features.values()), default=256),
            noise_shape=(cfg.chunk_size, cfg.max_action_dim),
        )
        self._record_prefix()
        install_cached_rope()
        reuse_prefix_projections(wx)
        install_fast_forward(wx)

    # ----- hook points (names, checks, hooks(), run_with_cache(): HookRegistry) ------------------
    def check_hook(self, name: str, editing: bool = True) -> tuple[str, int, str]:
        module, layer, kind = super().check_hook(name, editing)
        if editing and module == "vlm" and layer == self.info.n_vlm_layers - 1 and kind != "resid_pre":
            warnings.warn(f"{name}: the last VLM layer's output never reaches the actions (the expert reads "
                          f"layer inputs); steering it has no effect", stacklevel=3)
        return module, layer, kind

    def _attach(self, name: str) -> list:
        module, l, kind = parse_hook_name(name)
        layer = self._layers[module][l]
        if kind == "resid_pre":
            def resid_pre(mod, args):
                new = self._run(name, args[0])
                if new is not None:
                    args[0].copy_(new)  # in place: the layer's skip connection reads this tensor too
            return [layer.input_layernorm.register_forward_pre_hook(resid_pre)]
        if kind == "mlp.act":
            def mlp_act(mod, args):
                new = self._run(name, args[0])
                return None if new is None else (new, *args[1:])
            return [layer.mlp.down_proj.register_forward_pre_hook(mlp_act)]

        def resid_mid(mod, args):
            self._resid_mid[name] = args[0]

        def resid_post(mod, args, output):
            resid = self._resid_mid.pop(name) + output
            new = self._run(name, resid)
            return None if new is None else output + (new - resid)

        return [layer.post_attention_layernorm.register_forward_pre_hook(resid_mid),
                layer.mlp.register_forward_hook(resid_post)]

    def _record_prefix(self) -> None:
        """Record each prefix pass's pad mask (hooks find the last valid token, "pos=last") and layout."""
        inner = self.policy.model
        embed_prefix = inner.embed_prefix

        def embed_prefix_recording(*args, **kwargs):
            embs, pad_masks, att_masks = embed_prefix(*args, **kwargs)
            self._pad_mask = pad_masks
            # lerobot's prefix: [image tokens][instruction tokens][state token]
            self._text_ids = kwargs["lang_tokens"] if "lang_tokens" in kwargs else args[2]
            n_text = self._text_ids.shape[1]
            n_state = int(kwargs.get("state", args[4] if len(args) > 4 else None) is not None)
            t = embs.shape[1]
            self._layout = dict(image=slice(0, t - n_text - n_state), text=slice(t - n_text - n_state, t - n_state),
                                state=slice(t - n_state, t))
            return embs, pad_masks, att_masks

        inner.embed_prefix = embed_prefix_recording

    # ----- acting ------------------------------------------------------------------------------
    def reset(self) -> None:
        self.policy.reset()
        self.control_step = None

    def prepare(self, obs: dict) -> dict:
        """A LeRobot-format observation (as from core.sim) through the policy's pre-processor."""
        obs = dict(obs)
        if self.state_keys != ["observation.state"]:
            missing = [k for k in self.state_keys if k not in obs]
            if missing:
                raise KeyError(f"this model's state needs {self.state_keys}; the observation lacks {missing}")
            obs["observation.state"] = torch.cat([torch.as_tensor(obs[k]).float() for k in self.state_keys], -1)
        return self.preprocessor(obs)

    @torch.no_grad()
    def select_action(self, obs: dict, step: int | None = None, noise: torch.Tensor | None = None) -> np.ndarray:
        """One action (numpy [action_dim]); a new chunk is computed when the queue is empty."""
        self.control_step = step
        batch = self.prepare(obs)
        action = self.policy.select_action(batch, noise=noise)
        action = self.postprocessor(action)
        return action.squeeze(0).cpu().numpy().astype(np.float64)

    def needs_new_chunk(self) -> bool:
        """True when the next select_action computes a new chunk (and so needs fresh images)."""
        return self.policy._check_get_actions_condition() if hasattr(self.policy, "_queues") else True

    def _inputs(self, obs: dict) -> tuple:
        """The one preparation path of predict_chunk, action_chunk and run_prefix (the calls of lerobot's
        _get_action_chunk): (images, image masks, language tokens, language mask, state)."""
        p = self.policy
        batch = p._prepare_batch(self.prepare(obs))
        images, img_masks = p.prepare_images(batch)
        return (images, img_masks, batch["observation.language.tokens"],
                batch["observation.language.attention_mask"], p.prepare_state(batch))

    def _chunks(self, obs: dict, noise: torch.Tensor | None) -> torch.Tensor:
        """[B, chunk, action_dim] in real action units, differentiable (lerobot's predict_action_chunk is
        no_grad): the denoised chunks through the policy's own post-processor (plain tensor ops)."""
        p = self.policy
        actions = p.model.sample_actions(*self._inputs(obs), noise=noise)
        actions = actions[:, :, : p.config.action_feature.shape[0]]
        if p.config.adapt_to_pi_aloha:
            actions = p._pi_aloha_encode_actions(actions)
        return self.postprocessor(actions)

    def action_chunk(self, obs: dict, noise: torch.Tensor | None = None) -> torch.Tensor:
        """[chunk, action_dim] in real action units, differentiable: what predict_chunk returns, as a tensor."""
        return self._chunks(obs, noise)[0]

    @torch.no_grad()
    def predict_chunk(self, obs: dict, step: int | None = None, noise: torch.Tensor | None = None) -> np.ndarray:
        """A whole action chunk [chunk, action_dim] ([B, chunk, action_dim] for a batch), bypassing the queue."""
        self.control_step = step
        return self._chunks(obs, noise).squeeze(0).cpu().numpy().astype(np.float64)

    @torch.no_grad()
    def run_prefix(self, obs: dict, step: int | None = None) -> None:
        """Only the VLM prefix pass (vlm.* hooks fire): a cheap way to read the residual stream."""
        from lerobot.policies.smolvla.modeling_smolvla import make_att_2d_masks

        self.control_step = step
        images, img_masks, tokens, lang_mask, state = self._inputs(obs)
        inner = self.policy.model
        embs, pad, att = inner.embed_prefix(images, img_masks, tokens, lang_mask, state=state)
        inner.vlm_with_expert.forward(attention_mask=make_att_2d_masks(pad, att),
                                      position_ids=torch.cumsum(pad, dim=1) - 1, past_key_values=None,
                                      inputs_embeds=[embs, None], use_cache=inner.config.use_cache,
                                      fill_kv_cache=True)

    def text_tokens(self) -> list[str]:
        """The instruction's tokens at prefix_layout()["text"] in the last prefix pass (row 0), as strings."""
        return [self.policy.model.vlm_with_expert.processor.tokenizer.decode([int(i)]) for i in self._text_ids[0]]

    @torch.no_grad()
    def action_attention(self, obs: dict, noise: torch.Tensor | None = None) -> torch.Tensor:
        """[T_prefix]: the action expert's attention on each prefix token while it computes the chunk — the
        softmax weights SmolVLA's eager attention uses, mean over heads, chunk positions, expert layers and
        denoising steps (each row's remaining share goes to the expert's own tokens)."""
        wx = self.policy.model.vlm_with_expert
        forward, attend = wx.forward, wx.eager_attention_forward
        rows, denoising = [], [False]

        def forward_flagged(*args, **kwargs):
            embeds = kwargs.get("inputs_embeds", args[3] if len(args) > 3 else None)
            denoising[0] = embeds is not None and embeds[0] is None  # [prefix, suffix]: prefix None = a denoising step
            return forward(*args, **kwargs)

        def attend_recorded(mask, batch_size, head_dim, q, k, v):
            if denoising[0]:
                kh = k.repeat_interleave(q.shape[2] // k.shape[2], dim=2)  # the K/V head groups, as eager expands them
                w = torch.einsum("bqhd,bshd->bhqs", q.float(), kh.float()) * head_dim ** -0.5
                rows.append(w.masked_fill(~mask[:, None], float("-inf")).softmax(-1)[0].mean((0, 1)))
            return attend(mask, batch_size, head_dim, q, k, v)

        saved = {k: vars(wx)[k] for k in ("forward", "eager_attention_forward") if k in vars(wx)}
        wx.forward, wx.eager_attention_forward = forward_flagged, attend_recorded  # LeRobot's eager path runs
        try:
            self._chunks(obs, noise)
        finally:
            del wx.forward, wx.eager_attention_forward
            vars(wx).update(saved)  # the denoising forward back in place
        t = self._pad_mask.shape[1]
        return torch.stack([r[:t] for r in rows]).mean(0)

    def example_observation(self, task: str = "pick up the object and place it in the basket", seed: int = 0) -> dict:
        """A valid synthetic LeRobot observation (random image and state), for tests and prompt pairs."""
        g = torch.Generator().manual_seed(seed)
        obs = {"task": task}
        for key, feat in self.policy.config.image_features.items():
            obs[key] = torch.rand(feat.shape, generator=g)
        if self.policy.config.robot_state_feature:
            n = self.policy.config.robot_state_feature.shape[0]
            obs["observation.state"] = torch.randn(n, generator=g) * 0.1
            if len(self.state_keys) > 1:  # the robot's 8-D state, the rest as environment state
                obs["observation.state"], obs["observation.environment_state"] = obs["observation.state"].split([8, n - 8])
        return obs

    # ----- weights -----------------------------------------------------------------------------
    def language_weights(self) -> LanguageWeights:
        wx = self.policy.model.vlm_with_expert
        text = wx.get_vlm_model().text_model
        return LanguageWeights(
            down_proj=[l.mlp.down_proj.weight.detach() for l in self._layers["vlm"]],
            unembed=wx.vlm.lm_head.weight.detach(),
            final_norm=text.norm.weight.detach(),
            tokenizer=wx.processor.tokenizer,
            name=self.info.name,
        )
