"""Residual directions: build one per layer from what the policy does, save it with its provenance, draw
random directions of the same norm (its open-loop scan: core/analysis/direction_scan.py; what it is:
core/analysis/direction_explain.py).

    v_l (caa)  = mean over frames of  mean_t R_l⁺[t] − mean_t R_l⁻[t]     (contrastive activation addition;
                 prompts of unequal length: the mean over aligned rows, see aligned_difference)
    v_l (grad) = mean over frames of  Σ_t ∂m/∂R_l[t]  on the plain instruction, rescaled to ‖v_l (caa)‖

R_l is the residual at `vlm.L{l}.resid_pre` and t runs over the valid prefix tokens of the chosen positions
("all", "text", "image", "state": named by the model's prefix_layout()); for grad, over every pass of the
chunk that a steer at those positions edits (LlamaVLA: also its decoding passes' one token each, under "all").
The contrast (+, −) comes from the metric's row of core.analysis.contrasts; "+" is the side that raises the
metric, so +α·v pushes it up for both methods. Both are saved at the contrast's own size, so α = 1 is about as large an edit as the prompt
difference, whatever the method: `dir:L6:v=NAME@10` means ten times that.

A direction file is NAME.safetensors (tensors "L{l}" [d_model], and "pc.L{l}" [k, d_model]: the top
principal axes of the plain-instruction residual scaled by their standard deviations, which random-dir's
cov=resid draws from) plus NAME.json beside it (layers, hook point, method, metric, contrast, positions,
frames, norms, provenance: the policy's and the tensors' SHA-256). Loading checks the two belong together.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from core.files import LoadError, check_safetensors, read_json
from core.hashes import policy_sha256, sha256_file
from core.models.hooks import chunk_noise, hook_name
from core.paths import ASSETS, allowed_path, cache_dir

METHODS = ("caa", "grad")
POSITIONS = ("all", "text", "image", "state")
COVS = ("iso", "resid")  # a random direction's distribution: isotropic, or the residual's own covariance
N_PCS = 32
DIRECTION_DIRS = (ASSETS / "directions",)


def user_dir() -> Path:
    return cache_dir("directions")


@dataclass
class Direction:
    vectors: dict[int, torch.Tensor]  # layer -> [d_model]
    pcs: dict[int, torch.Tensor] = field(default_factory=dict)  # layer -> [k, d_model], cov ≈ pcsᵀ pcs
    hook: str = "resid_pre"
    method: str = "caa"
    metric: str = "speed"
    contrast: tuple[str, str] = ("quickly ", "slowly ")
    positions: str = "all"
    frames: dict = field(default_factory=dict)  # n, source, seed, noise_seed
    meta: dict = field(default_factory=dict)  # norms, cos with caa (grad), model, provenance, wall_s
    name: str = ""
    path: str = ""

    @property
    def layers(self) -> list[int]:
        return sorted(self.vectors)

    def vector(self, layer: int) -> torch.Tensor:
        if layer not in self.vectors:
            raise ValueError(f"direction {self.name or self.path!r} has no layer {layer}: it holds layers "
                             f"{_ranges(self.layers)}")
        return self.vectors[layer]

    def norm(self, layer: int) -> float:
        return float(self.vector(layer).norm())

    def info(self) -> dict:
        """What the JSON file records (everything but the tensors)."""
        d = {k: v for k, v in asdict(self).items() if k not in ("vectors", "pcs", "path")}
        d.update(layers=self.layers, hook_point=[hook_name("vlm", l, self.hook) for l in self.layers],
                 norms={str(l): round(self.norm(l), 6) for l in self.layers}, contrast=list(self.contrast))
        return d


def _ranges(layers) -> str:
    return f"{layers[0]}..{layers[-1]}" if layers and layers == list(range(layers[0], layers[-1] + 1)) else str(layers)


# ----- files -----------------------------------------------------------------------------------

def saved_directions() -> dict[str, Path]:
    """name -> file of every saved direction (assets/directions/ first, then the user dir; a name found in
    both is the shipped one, as resolve_direction finds it)."""
    out: dict[str, Path] = {}
    for d in [*DIRECTION_DIRS, user_dir()]:
        for f in sorted(d.glob("*.safetensors")) if d.is_dir() else []:
            out.setdefault(f.stem, f)
    return out


def resolve_direction(name_or_path: str) -> Path:
    """A *.safetensors path, or a name under assets/directions/ or the user dir."""
    p = Path(name_or_path)
    if p.suffix == ".safetensors" and p.exists():
        return allowed_path(p, "direction file")  # a remote dashboard reads only assets and the cache
    dirs = [*DIRECTION_DIRS, user_dir()]
    for d in dirs:
        if (d / f"{name_or_path}.safetensors").exists():
            return allowed_path(d / f"{name_or_path}.safetensors", "direction file")
    known = sorted(saved_directions())
    raise FileNotFoundError(f"direction {name_or_path!r} not found in {[str(d) for d in dirs]}; known: {known}; "
                            f"build one with `vlalens direction build --name NAME`")


def save_direction(d: Direction, name_or_path: str | Path) -> Path:
    """NAME.safetensors + NAME.json (a bare name goes to the user dir); both written tmp + rename."""
    import os

    from safetensors.torch import save_file

    p = Path(name_or_path)
    if p.suffix != ".safetensors":
        p = user_dir() / f"{name_or_path}.safetensors"
    p.parent.mkdir(parents=True, exist_ok=True)
    tensors = {f"L{l}": v.float().contiguous() for l, v in d.vectors.items()}
    tensors.update({f"pc.L{l}": v.float().contiguous() for l, v in d.pcs.items()})
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    save_file(tensors, str(tmp))
    os.chmod(tmp, 0o644)  # safetensors writes 0600; a direction is as shareable as its JSON
    os.replace(tmp, p)
    info = d.info()
    info["name"] = d.name or p.stem
    info["tensors_sha256"] = sha256_file(p)
    js = p.with_suffix(".json")
    tmp = js.with_name(f".{js.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(info, indent=1))
    os.replace(tmp, js)
    return p


def load_direction(name_or_path: str) -> Direction:
    """LoadError naming the file when it is corrupt or its JSON does not belong to it."""
    from safetensors import safe_open

    p = resolve_direction(name_or_path)
    check_safetensors(p, "direction file")
    info = read_json(p.with_suffix(".json"), "direction metadata")
    if info.get("tensors_sha256") != sha256_file(p):
        raise LoadError(f"direction {p}: its tensors do not match {p.with_suffix('.json').name} "
                        f"(tensors_sha256 differs): rebuild it or restore the pair")
    vectors, pcs = {}, {}
    with safe_open(str(p), framework="pt") as f:
        for k in f.keys():
            (pcs if k.startswith("pc.") else vectors)[int(k.rsplit("L", 1)[1])] = f.get_tensor(k)
    if not vectors or any(v.ndim != 1 for v in vectors.values()):
        raise LoadError(f"corrupt direction file {p}: expected tensors L<layer> of shape [d_model]")
    keys = ("hook", "method", "metric", "positions", "frames", "meta")
    return Direction(vectors, pcs, contrast=tuple(info.get("contrast", ("", ""))), name=info.get("name", p.stem),
                     path=str(p), **{k: info[k] for k in keys if k in info})


_CACHE: dict[tuple, Direction] = {}


def cached_direction(name_or_path: str) -> Direction:
    """load_direction, once per file version (a steer builds its hooks at every chunk under a controller)."""
    p = resolve_direction(name_or_path)
    st = p.stat()
    key = (str(p.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _CACHE:
        if len(_CACHE) > 8:
            _CACHE.clear()
        _CACHE[key] = load_direction(str(p))
    return _CACHE[key]


def check_fits(d: Direction, model, layer: int) -> torch.Tensor:
    """The direction's vector at `layer`, checked against the model (layer range, width)."""
    model.check_layer("vlm", layer)
    v = d.vector(layer)
    if v.shape[0] != model.info.d_model:
        raise ValueError(f"direction {d.name!r} is {v.shape[0]}-wide, the model's residual is {model.info.d_model}")
    return v


# ----- positions -------------------------------------------------------------------------------

def position_mask(model, positions: str, n_tokens: int, pad_mask: torch.Tensor | None) -> torch.Tensor:
    """[B, T] bool: the valid prefix tokens of `positions` in the current VLM pass (`pad_mask`: the hook
    context's; None: every token valid). A pass whose length is not the prefix's (a decoding pass of one
    token) holds none of the named inputs ("all" still applies)."""
    pad = pad_mask
    if pad is None or pad.shape[-1] != n_tokens:
        pad = torch.ones(1, n_tokens, dtype=torch.bool)
    mask = pad.bool().clone()
    if positions in ("all", "last"):
        if positions == "last":
            from core.models.hooks import last_token_index

            keep = torch.zeros_like(mask)
            keep[torch.arange(len(mask)), last_token_index(mask)] = True
            mask = keep
        return mask
    layout = model.prefix_layout()
    if not layout or max(s.stop for s in layout.values()) != n_tokens:
        return torch.zeros_like(mask)
    sel = torch.zeros(n_tokens, dtype=torch.bool)
    sel[layout[positions]] = True
    return mask & sel[None]


def check_positions(positions: str, allowed=POSITIONS) -> str:
    if positions not in allowed:
        raise ValueError(f"positions {positions!r}: expected one of {', '.join(allowed)}")
    return positions


# ----- build -----------------------------------------------------------------------------------

def default_contrast(metric: str, model=None) -> tuple[str, str]:
    """The metric's (+, −) pair from the shared table (core.analysis.contrasts)."""
    from core.analysis.contrasts import contrast_for

    return tuple(contrast_for(metric, model))


@torch.no_grad()
def aligned_difference(r_pos, r_neg, e_pos, e_neg) -> torch.Tensor:
    """CAA's mean_t R⁺[t] − mean_t R⁻[t] for prompts of equal length; for prompts of unequal length ("the milk"
    vs "the alphabet soup") the mean over aligned rows: the common leading and trailing tokens (rows whose
    embedded tokens e⁺, e⁻ are equal) pair one to one, and the differing span counts as one row (its mean).
    A plain difference of means there would weight every shared token by 1/n⁺ − 1/n⁻, and a shared token of
    huge norm (the attention-sink rows, norm ~1000 from the middle layers on) would swamp the direction."""
    if len(r_pos) == len(r_neg):
        return r_pos.mean(0) - r_neg.mean(0)
    n = min(len(e_pos), len(e_neg))
    same = [bool(torch.equal(e_pos[t], e_neg[t])) for t in range(n)]
    a = same.index(False) if False in same else n
    tail = [bool(torch.equal(e_pos[-1 - t], e_neg[-1 - t])) for t in range(n - a)]
    b = tail.index(False) if False in tail else n - a
    span_pos, span_neg = r_pos[a:len(r_pos) - b], r_neg[a:len(r_neg) - b]
    rows = [r_pos[:a] - r_neg[:a], r_pos[len(r_pos) - b:] - r_neg[len(r_neg) - b:]]
    if len(span_pos) and len(span_neg):  # (a word only inserted on one side has no row to pair with)
        rows.append((span_pos.mean(0) - span_neg.mean(0))[None])
    return torch.cat(rows).mean(0)


def _resid(model, obs, names, positions):
    """{name: [n_valid, d]} the residual rows at `positions` of one prefix pass (row 0 of the batch)."""
    out = {}

    def read(act, ctx):
        out.setdefault(ctx.name, act[0][position_mask(model, positions, act.shape[1], ctx.pad_mask)[0]].float())

    with model.hooks([(n, read) for n in names], editing=False):
        model.run_prefix(obs)
    return out


def _grads(model, obs, fn, noise, names, positions) -> tuple[float, dict]:
    """metric and {name: Σ over `positions` of ∂m/∂R [d]} on one frame (one backward pass for all layers),
    over every fire of each point (LlamaVLA: the prefix pass, then one pass per further action token), as a
    steer at those positions edits them."""
    from core.analysis.attribution import metric_pass

    def keep(act, ctx):
        return position_mask(model, positions, act.shape[1], ctx.pad_mask)[0]

    m, taps = metric_pass(model, obs, fn, noise, names, mask=keep)
    return m, {n: g[mask].sum(0) for n, (_, g, mask) in taps.items()}


def build_direction(model, frames, metric: str = "speed", method: str = "caa", contrast=None, layers=None,
                    positions: str = "all", noise_seed: int = 0, n_pcs: int = N_PCS, frames_info: dict | None = None,
                    log=None) -> Direction:
    """One direction per layer of `layers` (default: the steerable VLM layers) from `frames` (see module doc)."""
    from core.analysis.attribution import at_frame, metric_fn, parse_layers, task_of, with_task
    from core.analysis.contrasts import base_instruction, contrast_prompts

    if method not in METHODS:
        raise ValueError(f"method {method!r}: expected one of {', '.join(METHODS)}")
    check_positions(positions)
    fn = metric_fn(metric)
    layers = parse_layers(layers, model)
    contrast = tuple(contrast) if contrast else default_contrast(metric, model)
    frames = list(frames)
    if not frames:
        raise ValueError("no frames to build a direction from")
    names = [hook_name("vlm", l, "resid_pre") for l in layers]
    key = hook_name("vlm", 0, "resid_pre")  # the embedded tokens: which rows of two prompts are the same token
    diff = {n: torch.zeros(model.info.d_model) for n in names}
    grad = {n: torch.zeros(model.info.d_model) for n in names}
    rows: dict[str, list] = {n: [] for n in names}
    t0 = time.perf_counter()
    for i, obs in enumerate(frames):
        task = task_of(obs)
        p_text, n_text = contrast_prompts(task, contrast)
        reads = list(dict.fromkeys(names + [key]))
        r_pos, r_neg = _resid(model, with_task(obs, p_text), reads, positions), _resid(model, with_task(obs, n_text), reads, positions)
        plain = _resid(model, with_task(obs, base_instruction(task)), names, positions)
        if not len(next(iter(plain.values()))):
            raise ValueError(f"positions={positions!r}: this model's prefix has no such tokens")
        for n in names:
            diff[n] += aligned_difference(r_pos[n], r_neg[n], r_pos[key], r_neg[key])
            rows[n].append(plain[n])
        if method == "grad":
            _, g = _grads(model, with_task(obs, base_instruction(task)), at_frame(fn, obs), chunk_noise(model, noise_seed + i),
                          names, positions)
            for n in names:
                grad[n] += g[n]
        if log and (i + 1) % 4 == 0:
            log(f"[direction] {i + 1}/{len(frames)} frames ({time.perf_counter() - t0:.0f} s)")
    vectors, pcs, meta = {}, {}, {"cos_caa": {}, "grad_norm": {}}
    for l, n in zip(layers, names):
        v = diff[n] / len(frames)
        if method == "grad":
            g = grad[n] / len(frames)
            meta["grad_norm"][str(l)] = float(g.norm())  # metric change per unit push along g
            meta["cos_caa"][str(l)] = float(torch.nn.functional.cosine_similarity(g, v, dim=0))
            v = g / g.norm().clamp_min(1e-12) * v.norm()
        vectors[l] = v
        x = torch.cat(rows[n]).double()
        x = x - x.mean(0)
        _, s, vh = torch.linalg.svd(x, full_matrices=False)
        k = min(n_pcs, len(s))
        pcs[l] = (s[:k, None] / max(len(x) - 1, 1) ** 0.5 * vh[:k]).float()
    meta.update(model=model.info.name, policy_sha256=policy_sha256(model),
                wall_s=round(time.perf_counter() - t0, 1), noise_seed=noise_seed)
    if method == "caa":
        meta.pop("cos_caa"), meta.pop("grad_norm")
    info = dict(n=len(frames), **(frames_info or {}))
    return Direction(vectors, pcs, "resid_pre", method, metric if isinstance(metric, str) else "custom", contrast,
                     positions, info, meta)


def object_direction(model, frames, obj: str, layers=None, noise_seed: int = 0, source: str = "") -> Direction:
    """The `toward:OBJ` direction: CAA at the instruction's tokens between the instruction naming OBJ and the
    task's own (the contrast table's row for toward:), saved in the user dir as `toward_OBJ` (spaces as
    underscores) so `dir:L{l}:v=toward_OBJ` steers along it. What the dashboard's "steer towards" builds."""
    metric = f"toward:{obj}"
    d = build_direction(model, frames, metric=metric, layers=layers, positions="text", noise_seed=noise_seed,
                        frames_info=dict(source=source or "frames"))
    d.name = metric.replace(":", "_").replace(" ", "_")
    save_direction(d, d.name)
    return d


# ----- random directions of the same norm ------------------------------------------------------

def random_direction(d: Direction, layer: int, draw: int, cov: str = "iso") -> torch.Tensor:
    """Draw `draw` of a random direction as long as d's at `layer`: isotropic Gaussian (cov=iso), or from
    the residual's own covariance in its top principal axes (cov=resid). Seeded by (layer, draw, cov)."""
    if cov not in COVS:
        raise ValueError(f"cov={cov!r}: expected one of {', '.join(COVS)}")
    v = d.vector(layer)
    g = torch.Generator().manual_seed(int(np.random.SeedSequence([int(layer), int(draw), COVS.index(cov)]).generate_state(1)[0]))
    if cov == "iso":
        r = torch.randn(v.shape[0], generator=g)
    else:
        if layer not in d.pcs:
            raise ValueError(f"direction {d.name!r} holds no residual covariance for layer {layer}: use cov=iso")
        pc = d.pcs[layer].float()
        r = torch.randn(pc.shape[0], generator=g) @ pc
    return r / r.norm() * v.norm()
