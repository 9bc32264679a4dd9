"""Image-region saliency: where in the camera image an action metric comes from, three ways, each checked.

    gradient    integrated gradients (Captum) from a baseline image to the frame, summed per cell
    occlusion   metric(frame) − metric(frame with one cell replaced by the baseline)   (Captum's Occlusion)
    attention   the action's attention onto each image token: model.action_attention (SmolVLA: the
                expert's queries, mean over heads, layers and denoising steps; LlamaVLA: the action
                tokens' queries, mean over heads and layers)

A map is a [g, g] grid per camera, one cell per image token (g² tokens per camera, read from the model's
prefix layout), so the three maps compare cell for cell. The baseline image is grey (0.5) or the frame
blurred. The chunk is computed with fixed noise per frame (model.action_chunk), so the metric is a
deterministic function of the image.

Faithfulness (the check), two tests with each of the two baselines:
    deletion    the frame with a map's top-k cells (by |value|) taken from the baseline image:
                |metric(edited) − metric(frame)|
    insertion   the baseline image with the frame's top-k cells put back:
                |metric(edited) − metric(baseline image)|
each against k random cells (many draws, the same draws for every map, test and baseline). The check
computes every metric itself, with frame i's noise, so |Δ| is the edit's effect alone. The baseline the
maps were made with ("own") favours them — occlusion's map *is* one-cell deletion with it — so the other
baseline is scored too. A map counts as an explanation under one test and baseline only where its mean
excess over random (over k and frames) has a bootstrap CI above 0.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from core.models.hooks import chunk_noise

METHODS = ("gradient", "occlusion", "attention")
BASELINES = ("grey", "blur")
TESTS = ("deletion", "insertion")


@dataclass
class FrameSaliency:
    """The maps of one frame on one camera."""

    camera: str
    metric: float  # the metric on the unedited frame
    maps: dict[str, np.ndarray]  # method -> [g, g]
    ig_delta: float | None = None  # integrated gradients' completeness error (sum of attributions − Δ metric)
    baseline: str = "grey"  # the baseline image the maps were made with


@dataclass
class Curves:
    """One test with one baseline over frames: |Δ metric| when the top-k cells vs k random cells are changed."""

    test: str  # deletion or insertion
    baseline: str  # grey or blur
    own: bool  # the maps were made with this baseline
    ks: list[int]
    top: dict[str, np.ndarray]  # method -> [frames, len(ks)]
    random: np.ndarray  # [frames, len(ks), draws]
    summary: dict[str, dict] = field(default_factory=dict)  # method -> excess over random with its CI


def metric_of(name: str):
    """An action metric by name: core.analysis.attribution's (speed, vertical, gripper, toward:OBJ) or
    "action:N", the mean of action dimension N over the chunk."""
    from core.analysis.attribution import metric_fn

    if isinstance(name, str) and name.startswith("action:"):
        try:
            dim = int(name.split(":", 1)[1])
        except ValueError:
            raise ValueError(f"metric {name!r}: expected action:N with N an action dimension (0, 1, …)") from None

        def action_dim(chunk):
            if not 0 <= dim < chunk.shape[-1]:
                raise ValueError(f"metric {name!r}: action dimensions are 0..{chunk.shape[-1] - 1}")
            return chunk[..., dim].mean()

        action_dim.__name__ = name
        return action_dim
    return metric_fn(name)


def check_methods(methods) -> list[str]:
    methods = [methods] if isinstance(methods, str) else list(methods)
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise ValueError(f"saliency method {bad or methods}: expected one or more of {', '.join(METHODS)}")
    return methods


def camera_of(model, camera: str | None) -> str:
    cams = list(model.info.cameras)
    if camera is None:
        return cams[0]
    key = camera if camera.startswith("observation.images.") else f"observation.images.{camera}"
    if key not in cams:
        raise ValueError(f"camera {camera!r}: this model reads {', '.join(c.removeprefix('observation.images.') for c in cams)}")
    return key


def token_grid(model, obs: dict, camera: str) -> int:
    """g: the camera's image tokens form a g×g grid (SmolVLA: after pixel shuffle; LlamaVLA: the patches)."""
    model.run_prefix(obs, step=model.control_step)  # a map inside a rollout keeps its step (steps= windows)
    image = model.prefix_layout()["image"]
    n = (image.stop - image.start) // len(model.info.cameras)
    g = math.isqrt(n)
    if g * g != n:
        raise ValueError(f"{n} image tokens per camera do not form a square grid")
    return g


def _image(obs: dict, camera: str) -> torch.Tensor:
    """The camera's image of an observation as float [1, 3, H, W]."""
    img = torch.as_tensor(obs[camera]).float()
    return img[None] if img.ndim == 3 else img


def _cells(size: int, g: int) -> list[tuple[int, int]]:
    edges = np.linspace(0, size, g + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


def baseline_image(img: torch.Tensor, kind: str = "grey") -> torch.Tensor:
    if kind not in BASELINES:
        raise ValueError(f"baseline {kind!r}: expected one of {', '.join(BASELINES)}")
    if kind == "grey":
        return torch.full_like(img, 0.5)
    from torchvision.transforms.functional import gaussian_blur

    k = max(3, (img.shape[-1] // 8) | 1)
    return gaussian_blur(img, [k, k], [k / 3, k / 3])


def replace_cells(img: torch.Tensor, base: torch.Tensor, cells, g: int) -> torch.Tensor:
    """img [1, 3, H, W] with the listed (row, col) cells of a g×g grid taken from `base`."""
    out = img.clone()
    rows, cols = _cells(img.shape[-2], g), _cells(img.shape[-1], g)
    for r, c in cells:
        (y0, y1), (x0, x1) = rows[r], cols[c]
        out[..., y0:y1, x0:x1] = base[..., y0:y1, x0:x1]
    return out


def pool(pixels: torch.Tensor, g: int) -> np.ndarray:
    """[H, W] -> [g, g] sums per cell."""
    rows, cols = _cells(pixels.shape[-2], g), _cells(pixels.shape[-1], g)
    return np.array([[float(pixels[y0:y1, x0:x1].sum()) for x0, x1 in cols] for y0, y1 in rows])


class _Metric:
    """metric(action_chunk) as a function of the camera image alone (everything else of `obs` fixed)."""

    def __init__(self, model, obs, camera, fn, noise):
        self.model, self.obs, self.camera, self.fn, self.noise = model, obs, camera, fn, noise

    def __call__(self, imgs: torch.Tensor) -> torch.Tensor:  # [N, 3, H, W] -> [N]
        noise = None if self.noise is None else self.noise.clone()
        return torch.stack([self.fn(self.model.action_chunk({**self.obs, self.camera: x[None]}, noise))
                            for x in imgs])

    @torch.no_grad()
    def value(self, img: torch.Tensor) -> float:
        return float(self(img))


def frame_saliency(model, obs: dict, metric, methods=METHODS, camera: str | None = None, noise_seed: int = 0,
                   baseline: str = "grey", ig_steps: int = 16) -> FrameSaliency:
    """The chosen maps of one observation (LeRobot format, images [1, 3, H, W] in [0, 1])."""
    from captum.attr import IntegratedGradients, Occlusion

    methods = check_methods(methods)
    camera = camera_of(model, camera)
    from core.analysis.attribution import at_frame

    fn = at_frame(metric_of(metric), obs)
    img = _image(obs, camera)
    obs = {**obs, camera: img}
    g = token_grid(model, obs, camera)
    base = baseline_image(img, baseline)
    f = _Metric(model, obs, camera, fn, chunk_noise(model, noise_seed))
    out = FrameSaliency(camera, f.value(img), {}, baseline=baseline)
    if "gradient" in methods:
        with torch.enable_grad():
            attr, delta = IntegratedGradients(f).attribute(img, baselines=base, n_steps=ig_steps,
                                                           internal_batch_size=1, return_convergence_delta=True)
        out.maps["gradient"] = pool(attr[0].sum(0).detach(), g)
        out.ig_delta = float(delta.abs().max())
    if "occlusion" in methods:
        # One window per cell (stride = window), so each pixel's value is its cell's Δ metric; cell sizes
        # differ by a pixel where H is not a multiple of g, hence our own loop instead of Occlusion's grid
        # whenever it does not divide.
        h = img.shape[-1]
        if h % g == 0:
            with torch.no_grad():
                occ = Occlusion(f).attribute(img, sliding_window_shapes=(3, h // g, h // g), strides=(3, h // g, h // g),
                                             baselines=base)
            out.maps["occlusion"] = pool(occ[0, 0], g) / (h // g) ** 2
        else:
            out.maps["occlusion"] = np.array([[out.metric - f.value(replace_cells(img, base, [(r, c)], g))
                                               for c in range(g)] for r in range(g)])
    if "attention" in methods:
        with torch.no_grad():
            att = model.action_attention(obs, f.noise)
        image = model.prefix_layout()["image"]
        k = model.info.cameras.index(camera)
        n = g * g
        out.maps["attention"] = att[image.start + k * n: image.start + (k + 1) * n].float().numpy().reshape(g, g)
    return out


def faithfulness(model, frames: list[dict], maps: list[FrameSaliency], metric, ks=(1, 2, 4), draws: int = 8,
                 noise_seed: int = 0, seed: int = 0, log=None) -> dict[str, dict[str, Curves]]:
    """test -> baseline -> Curves: deletion and insertion of every map in `maps` (one FrameSaliency per frame),
    with each baseline, against `draws` random cell sets per k and frame. Frame i's chunk noise is
    chunk_noise(noise_seed + i) for every metric the check computes, the unedited frame's included."""
    from core.analysis.attribution import at_frame

    fn = metric_of(metric)
    methods = list(maps[0].maps)
    own = {s.baseline for s in maps}
    if len(own) > 1:
        raise ValueError(f"faithfulness: the maps were made with baselines {sorted(own)}: expected one")
    own = own.pop()
    if len(frames) != len(maps):
        raise ValueError(f"faithfulness: {len(frames)} frames but {len(maps)} maps: expected one map set per frame")
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    out = {t: {b: Curves(t, b, b == own, list(ks), {m: np.zeros((len(frames), len(ks))) for m in methods},
                         np.zeros((len(frames), len(ks), draws))) for b in BASELINES} for t in TESTS}
    for i, (obs, sal) in enumerate(zip(frames, maps)):
        img = _image(obs, sal.camera)
        g = next(iter(sal.maps.values())).shape[0]
        if max(ks) > g * g:
            raise ValueError(f"faithfulness k={max(ks)}: the grid has only {g * g} cells (k in 1..{g * g})")
        f = _Metric(model, {**obs, sal.camera: img}, sal.camera, at_frame(fn, obs), chunk_noise(model, noise_seed + i))
        cells = [(r, c) for r in range(g) for c in range(g)]
        bases = {b: baseline_image(img, b) for b in BASELINES}
        m0 = f.value(img)
        # test -> baseline -> (the image the cells come from, the image they go into, the latter's metric)
        edits = {"deletion": {b: (bases[b], img, m0) for b in BASELINES},
                 "insertion": {b: (img, bases[b], f.value(bases[b])) for b in BASELINES}}

        def change(picked, src, dst, ref):
            return abs(f.value(replace_cells(dst, src, [cells[o] for o in picked], g)) - ref)

        for j, k in enumerate(ks):
            tops = {m: np.argsort(-np.abs(sal.maps[m]).ravel(), kind="stable")[:k] for m in methods}
            picks = [rng.choice(len(cells), size=k, replace=False) for _ in range(draws)]
            for t in TESTS:
                for b in BASELINES:
                    curves = out[t][b]
                    for m in methods:
                        curves.top[m][i, j] = change(tops[m], *edits[t][b])
                    for d, pick in enumerate(picks):
                        curves.random[i, j, d] = change(pick, *edits[t][b])
        if log:
            log(f"[check] {i + 1}/{len(frames)} frames ({time.perf_counter() - t0:.0f} s)")
    for by_base in out.values():
        for curves in by_base.values():
            curves.summary = {m: excess_over_random(curves.top[m], curves.random) for m in methods}
    return out


def excess_over_random(top: np.ndarray, rand: np.ndarray) -> dict:
    """Per frame, mean over k of |Δ| top-k − mean |Δ| random-k; its mean over frames with a bootstrap 95 % CI
    (BCa where scipy can, percentile for fewer than 3 frames or constant data)."""
    from scipy.stats import bootstrap

    per_frame = (top - rand.mean(-1)).mean(-1)
    mean = float(per_frame.mean())
    lo = hi = mean
    method = "none (1 frame)"
    if len(per_frame) > 1 and np.ptp(per_frame) > 0:
        method = "BCa" if len(per_frame) >= 3 else "percentile"
        ci = bootstrap((per_frame,), np.mean, confidence_level=0.95, n_resamples=2000, method=method.lower(),
                       random_state=0).confidence_interval
        lo, hi = float(ci.low), float(ci.high)
    return dict(excess=mean, ci=[lo, hi], ci_method=method, n_frames=len(per_frame),
                faithful=bool(lo > 0), top_mean=float(top.mean()), random_mean=float(rand.mean()))


def rank_correlations(maps: list[FrameSaliency]) -> dict[str, float]:
    """Spearman correlation of every pair of maps over cells, mean over frames ("a~b" -> ρ)."""
    from scipy.stats import spearmanr

    methods = list(maps[0].maps)
    out = {}
    for a in range(len(methods)):
        for b in range(a + 1, len(methods)):
            rs = []
            for s in maps:
                x, y = s.maps[methods[a]].ravel(), s.maps[methods[b]].ravel()
                if np.ptp(x) > 0 and np.ptp(y) > 0:
                    rs.append(spearmanr(x, y).statistic)
            out[f"{methods[a]}~{methods[b]}"] = float(np.mean(rs)) if rs else float("nan")
    return out


def overlay(img: torch.Tensor, grid: np.ndarray, alpha: float = 0.45) -> np.ndarray:
    """uint8 [H, W, 3]: the image dimmed where |grid| (normalised to its max) is low and tinted with a
    heat colour where it is high, so the salient cells stand out on any image."""
    from matplotlib import colormaps

    im = torch.as_tensor(img).float().reshape(3, *img.shape[-2:]).permute(1, 2, 0).numpy()
    g = grid.shape[0]
    a = np.abs(grid)
    a = a / a.max() if a.max() > 0 else a
    rows, cols = _cells(im.shape[0], g), _cells(im.shape[1], g)
    heat = np.zeros(im.shape[:2])
    for r, (y0, y1) in enumerate(rows):
        for c, (x0, x1) in enumerate(cols):
            heat[y0:y1, x0:x1] = a[r, c]
    colour = colormaps["inferno"](heat)[..., :3]
    h = heat[..., None]
    out = (1 - alpha * h) * im * (0.25 + 0.75 * h) + alpha * h * colour
    return np.round(np.clip(out, 0, 1) * 255).astype(np.uint8)
