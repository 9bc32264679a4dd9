"""SAE latent steering (seed A — the SAE steering study of a Magma-style VLA — "control edit in latent
space") as a hook function.

At the hooked residual R: z = enc(R); z' = z + alpha*v (or chosen features +alpha / set to alpha);
R' = R + dec(z') - dec(z) by default (keep the reconstruction error, so alpha = 0 leaves R bit-for-bit
unchanged and the edit is exactly the decoded latent change), or R' = dec(z') with err=drop (the
seed's literal step 3, which also injects the SAE's reconstruction error into the model).
"""

from __future__ import annotations

import math
import warnings
from functools import lru_cache

import torch

from core.models.hooks import hook_name, last_token_index
from core.sae.saes import check_width, feature_range_check, hook_name_of, load_sae, resolve_sae_dir


class SaeEdit:
    """A hook fn `(act, ctx) -> act'` that edits SAE latents at every (or the last) valid token.

    With `record=True` each fire appends {step, z, z_edit} — latents at the last valid token before and
    after the edit (re-encoded), the raw material of co-activation analysis."""

    def __init__(self, sae, alpha: float, vector: torch.Tensor | None = None, features=(), mode: str = "add",
                 keep_error: bool = True, pos: str = "all", window=None, record: bool = False):
        if not math.isfinite(alpha):
            raise ValueError(f"alpha must be finite, got {alpha}")
        if vector is None and not features:
            raise ValueError("an SAE edit needs a steering vector or at least one feature")
        if mode not in ("add", "set") or (mode == "set" and vector is not None):
            raise ValueError(f"mode={mode!r}: 'add' (features or vector) or 'set' (features only)")
        if pos not in ("all", "last"):
            raise ValueError(f"pos={pos!r}: expected 'all' or 'last'")
        feature_range_check(sae, features)
        dt = sae.W_dec.dtype
        if vector is not None and vector.shape != (sae.cfg.d_sae,):
            raise ValueError(f"steering vector has shape {tuple(vector.shape)}, the SAE has d_sae={sae.cfg.d_sae}")
        self.sae, self.alpha, self.mode, self.keep_error, self.pos, self.window = sae, float(alpha), mode, keep_error, pos, window
        self.vector = None if vector is None else vector.to(dt)
        self.features = torch.tensor([int(f) for f in features], dtype=torch.long)
        self.record = record
        self.records: list[dict] = []

    def edit_latents(self, z: torch.Tensor) -> torch.Tensor:
        if self.vector is not None:
            return z + self.alpha * self.vector
        z2 = z.clone()
        if self.mode == "set":
            z2[:, self.features] = self.alpha
        else:
            z2[:, self.features] += self.alpha
        return z2

    @torch.no_grad()
    def __call__(self, act: torch.Tensor, ctx=None) -> torch.Tensor | None:
        step = getattr(ctx, "step", None)
        if self.window is not None and not self.window.active(step):
            return None
        mask = getattr(ctx, "pad_mask", None)
        x3 = act if act.ndim == 3 else act[None]
        sel = _token_mask(x3, mask, self.pos)
        x = x3[sel]  # [N, d]
        sae_dt = self.sae.W_dec.dtype
        z = self.sae.encode(x.to(sae_dt))
        z2 = self.edit_latents(z)
        if self.keep_error:
            new = x + (self.sae.decode(z2) - self.sae.decode(z)).to(x.dtype)
        else:
            new = self.sae.decode(z2).to(x.dtype)
        out = x3.clone()
        out[sel] = new
        if self.record:
            last = _token_mask(x3, mask, "last")
            self.records.append(dict(step=step, z=self.sae.encode(x3[last].to(sae_dt)).float().cpu(),
                                     z_edit=self.sae.encode(out[last].to(sae_dt)).float().cpu()))
        return out if act.ndim == 3 else out[0]


def _token_mask(x3: torch.Tensor, mask: torch.Tensor | None, pos: str) -> torch.Tensor:
    """Bool [B, T]: the valid tokens ('all') or the last valid token of each row ('last')."""
    B, T = x3.shape[:2]
    valid = mask.bool().to(x3.device) if mask is not None else torch.ones(B, T, dtype=torch.bool, device=x3.device)
    if pos == "all":
        return valid
    last = torch.zeros_like(valid)
    last[torch.arange(B), last_token_index(valid)] = True
    return last


@lru_cache(maxsize=8)
def _cached_sae(path: str):
    return load_sae(path)


def steer_sae(steer):
    """The SAE a steer names (its sae= option, else the default for its layer); cached per path."""
    path = str(resolve_sae_dir(steer.sae or None, layer=None if steer.sae else steer.layer))
    return _cached_sae(path)


def sae_hooks(model, steer, record: bool = False, vector: torch.Tensor | None = None) -> list[tuple[str, SaeEdit]]:
    """[(hook_name, fn)] applying one `SaeSteer` to `model` (HookedVLA or LlamaVLA); validates first.
    `vector` [d_sae] replaces the steer's own (a random-vector control's draw)."""
    from core.sae.vector import load_vector

    if not math.isfinite(steer.alpha):
        raise ValueError(f"sae steer alpha must be finite, got {steer.alpha}")
    model.check_layer("vlm", steer.layer)  # IndexError naming the valid layer range
    sae = steer_sae(steer)
    kind = hook_name_of(sae).rpartition(".")[2] if hook_name_of(sae).startswith("vlm.") else "resid_post"
    kind = kind if kind in ("resid_pre", "resid_post") else "resid_post"
    hook = hook_name("vlm", steer.layer, kind)
    if hook_name_of(sae) and hook_name_of(sae) != hook:
        warnings.warn(f"{sae.source}: trained on {hook_name_of(sae)}, attached at {hook}", stacklevel=2)
    check_width(sae, model.info.d_model, hook)
    if hook not in model.hook_names():
        raise ValueError(f"hook point {hook!r} not in the model; valid VLM layers are 0..{model.info.n_vlm_layers - 1}")
    if vector is None and steer.vector:
        vec = load_vector(steer.vector)
        if vec.v.shape[0] != sae.cfg.d_sae:
            raise ValueError(f"vector {steer.vector!r} has {vec.v.shape[0]} latents but SAE {sae.source} has {sae.cfg.d_sae}")
        if vec.layer is not None and vec.layer != steer.layer:
            warnings.warn(f"vector {steer.vector!r} was built at layer {vec.layer}, applied at {steer.layer}", stacklevel=2)
        vector = vec.v
    edit = SaeEdit(sae, steer.alpha, vector=vector, features=steer.features, mode=steer.mode,
                   keep_error=steer.keep_error, pos=steer.window.pos, window=steer.window, record=record)
    return [(hook, edit)]
