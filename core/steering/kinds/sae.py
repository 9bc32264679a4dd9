"""`sae:` — SAE latent steering at a VLM residual (seed A). The hooks live in core/sae/intervene.py.

    sae:L16:F345@8            feature 345 += 8 (mode=set: set it to 8)
    sae:L16:v=open_close@4    latents += 4·v, v a saved steering vector (name or path)
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import ClassVar

from core.steering.grammar import (SpecError, Window, format_alpha, format_options, parse_alpha, parse_window,
                                   split_alpha, split_options)
from core.steering.registry import Steer, register_steer


@register_steer
@dataclass(frozen=True)
class SaeSteer(Steer):
    layer: int
    alpha: float
    features: tuple[int, ...] = ()
    vector: str = ""
    mode: str = "add"  # add alpha (features or alpha*v) or set the features to alpha
    keep_error: bool = True  # R' = R + dec(z') - dec(z): alpha = 0 is exactly the unsteered model
    sae: str = ""  # SAE directory; empty = the model's default SAE for this layer
    window: Window = field(default_factory=Window)

    kind: ClassVar[str] = "sae"
    words: ClassVar[tuple[str, ...]] = ("sae",)
    example: ClassVar[str] = "sae:L16:v=open_close@4"

    @classmethod
    def parse(cls, word: str, body: str, text: str) -> SaeSteer:
        body, opts = split_options(body, text, {"pos", "steps", "mode", "err", "sae"})
        head, alpha = split_alpha(body, text)
        m = re.fullmatch(r"L(\d+):(.+)", head)
        if not m:
            raise SpecError(f"{text!r}: expected sae:L<layer>:F<i>[,F<j>...]@alpha or sae:L<layer>:v=<vector>@alpha")
        layer, target = int(m.group(1)), m.group(2)
        mode = opts.get("mode", "add")
        if mode not in ("add", "set"):
            raise SpecError(f"mode={mode!r} in {text!r}: expected 'add' or 'set'")
        err = opts.get("err", "keep")
        if err not in ("keep", "drop"):
            raise SpecError(f"err={err!r} in {text!r}: expected 'keep' or 'drop'")
        common = dict(layer=layer, alpha=parse_alpha(alpha, text), mode=mode, keep_error=err == "keep",
                      sae=opts.get("sae", ""), window=parse_window(opts, text))
        if target.startswith("v="):
            if mode == "set":
                raise SpecError(f"{text!r}: mode=set applies to features, not to a steering vector")
            return cls(vector=target[2:], **common)
        feats = []
        for f in target.split(","):
            if not re.fullmatch(r"F\d+", f.strip()):
                raise SpecError(f"feature {f!r} in {text!r}: expected F<index>, e.g. F345")
            feats.append(int(f.strip()[1:]))
        return cls(features=tuple(feats), **common)

    def format(self) -> str:
        target = f"v={self.vector}" if self.vector else ",".join(f"F{f}" for f in self.features)
        extra = [f"mode={self.mode}"] if self.mode != "add" else []
        extra += ["err=drop"] if not self.keep_error else []
        extra += [f"sae={self.sae}"] if self.sae else []
        return f"sae:L{self.layer}:{target}@{format_alpha(self.alpha)}{format_options(self.window, extra)}"

    def files(self) -> dict[str, list]:
        from core.sae.saes import resolve_sae_dir
        from core.sae.vector import resolve_vector

        sae = resolve_sae_dir(self.sae or None, layer=None if self.sae else self.layer) / "sae_weights.safetensors"
        return {"sae": [sae], "vector": [resolve_vector(self.vector)] if self.vector else []}

    def validate(self, model) -> None:
        self.hooks(model)  # loading the SAE and vector is the check

    def hooks(self, model, record: bool = False) -> list:
        from core.sae.intervene import sae_hooks

        return sae_hooks(model, self, record=record)
