"""Seed A (the SAE steering study of a Magma-style VLA) eq. 1: a steering vector in SAE latent space
from contrastive pairs, plus its storage.

    v = mean_i [ z(x_i+) - z(x_i-) ]   over features that survive two filters:
      - rarely active:   activation frequency over all 2N inputs below `min_freq`
      - shared:          active in both members of more than `max_both` of the pairs
Vectors are safetensors files (tensor "v", string metadata); `sae:L16:v=open_close@4` finds
`open_close.safetensors` in assets/sae/vectors/ or the user dir, or takes a path.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import torch

from core.paths import allowed_path
from core.sae.saes import ASSETS, user_dir

VECTOR_DIRS = (ASSETS / "vectors",)


@dataclass
class SteeringVector:
    v: torch.Tensor  # [d_sae]
    layer: int | None = None
    sae: str = ""
    table: list[dict] = field(default_factory=list)  # ranked features (see steering_vector)
    meta: dict = field(default_factory=dict)

    def top(self, n: int = 10) -> list[int]:
        return [r["feature"] for r in self.table[:n] if r["kept"]]


def steering_vector(z_pos: torch.Tensor, z_neg: torch.Tensor, min_freq: float = 0.05, max_both: float = 0.5,
                    layer: int | None = None, sae: str = "", **meta) -> SteeringVector:
    """Eq. 1 over N pairs of latents z_pos, z_neg [N, d_sae]; features failing a filter get 0."""
    if z_pos.shape != z_neg.shape or z_pos.ndim != 2:
        raise ValueError(f"pair latents must both be [N, d_sae], got {tuple(z_pos.shape)} and {tuple(z_neg.shape)}")
    zp, zn = z_pos.float(), z_neg.float()
    ap, an = zp > 0, zn > 0
    freq = (ap.float().mean(0) + an.float().mean(0)) / 2
    both = (ap & an).float().mean(0)
    delta = (zp - zn).mean(0)
    keep = (freq >= min_freq) & (both <= max_both)
    v = torch.where(keep, delta, torch.zeros_like(delta))
    # Ranked table: kept features by |delta| first, then the strongest dropped ones (for inspection).
    nz = delta != 0
    kept_idx = torch.nonzero(keep & nz).flatten()
    drop_idx = torch.nonzero(~keep & nz).flatten()
    order = [*kept_idx[torch.argsort(delta[kept_idx].abs(), descending=True)][:150].tolist(),
             *drop_idx[torch.argsort(delta[drop_idx].abs(), descending=True)][:50].tolist()]
    table = [dict(feature=i, delta=float(delta[i]), freq=float(freq[i]), both=float(both[i]),
                  pos_mean=float(zp[:, i].mean()), neg_mean=float(zn[:, i].mean()), kept=bool(keep[i]),
                  reason="" if keep[i] else ("rare" if freq[i] < min_freq else "shared")) for i in order]
    meta = dict(pairs=int(zp.shape[0]), min_freq=min_freq, max_both=max_both, n_kept=int(keep.sum()), **meta)
    return SteeringVector(v=v, layer=layer, sae=sae, table=table, meta=meta)


def save_vector(vec: SteeringVector, name_or_path: str | Path) -> Path:
    """Save to a path (*.safetensors) or, for a bare name, into the user vector dir."""
    from safetensors.torch import save_file

    p = Path(name_or_path)
    if p.suffix != ".safetensors":
        p = user_dir() / "vectors" / f"{name_or_path}.safetensors"
    p.parent.mkdir(parents=True, exist_ok=True)
    md = {k: json.dumps(v) for k, v in vec.meta.items()}
    md.update(layer=json.dumps(vec.layer), sae=vec.sae, table=json.dumps(vec.table[:50]))
    save_file({"v": vec.v.float().contiguous()}, str(p), metadata=md)
    return p


def resolve_vector(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".safetensors" and p.exists():
        return allowed_path(p, "steering vector file")  # a remote dashboard reads only assets and the cache
    dirs = [*VECTOR_DIRS, user_dir() / "vectors"]
    for d in dirs:
        if (d / f"{name_or_path}.safetensors").exists():
            return allowed_path(d / f"{name_or_path}.safetensors", "steering vector file")
    known = sorted({f.stem for d in dirs if d.is_dir() for f in d.glob("*.safetensors")})
    raise FileNotFoundError(f"steering vector {name_or_path!r} not found in {[str(d) for d in dirs]}; known: {known}")


def load_vector(name_or_path: str) -> SteeringVector:
    from safetensors import safe_open

    from core.files import LoadError, check_safetensors

    p = resolve_vector(name_or_path)
    check_safetensors(p, "steering vector file", keys=("v",))
    with safe_open(str(p), framework="pt") as f:
        v = f.get_tensor("v")
        md = f.metadata() or {}
    if v.ndim != 1:
        raise LoadError(f"corrupt steering vector file {p}: 'v' has shape {tuple(v.shape)}, expected [d_sae]")
    try:
        table = json.loads(md.pop("table", "[]"))
        layer = json.loads(md.pop("layer", "null"))
        sae = md.pop("sae", "")
        meta = {k: json.loads(x) for k, x in md.items()}
    except json.JSONDecodeError as e:
        raise LoadError(f"corrupt steering vector file {p}: metadata is not JSON ({e})") from None
    return SteeringVector(v=v, layer=layer, sae=sae, table=table, meta=dict(meta, path=str(p)))


def matched_random_vector(v: torch.Tensor, W_dec: torch.Tensor, seed: int) -> torch.Tensor:
    """The matched random control for steering vector `v` [d_sae] under decoder `W_dec` [d_sae, d]: v's
    nonzero values, shuffled onto as many features drawn (seeded) from outside v's support, then
    scaled so the residual edit α·(v_r @ W_dec) is exactly as long as α·(v @ W_dec). Same sparsity,
    same value spread, same push size; only the direction (which features) is random."""
    import numpy as np

    v = v.float()
    support = torch.nonzero(v).flatten()
    if support.numel() == 0:
        raise ValueError("the steering vector is all zeros: nothing to match")
    others = np.setdiff1d(np.arange(v.shape[0]), support.numpy())
    if others.size < support.numel():
        raise ValueError(f"the vector uses {support.numel()} of {v.shape[0]} features: too few left to draw from")
    rng = np.random.default_rng(seed)
    idx = torch.from_numpy(rng.choice(others, size=support.numel(), replace=False))
    vals = v[support][torch.from_numpy(rng.permutation(support.numel()))]
    out = torch.zeros_like(v)
    out[idx] = vals
    W = W_dec.float()
    target, got = (v @ W).norm(), (out @ W).norm()
    return out * (target / got) if got > 0 else out
