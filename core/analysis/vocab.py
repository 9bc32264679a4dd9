"""Vocabulary projection of FFN value vectors (Geva et al. 2022).

The value vector of neuron i of layer l is column i of down_proj[l]; its projection is
`unembed @ (g * w)`, where g is the final RMSNorm gain (on by default, `final_norm=False` skips it).
The RMS division of that norm is a positive per-vector scalar, so it changes no ranking and is left
out: scores are raw logits of the (gain-scaled) value vector. Both signs are kept: `pos` holds the
k most positive tokens (descending), `neg` the k most negative (ascending, most negative first).

The full table (all layers x all neurons x both signs x top-k) is computed once per weights
fingerprint and cached as an .npz under `cache_dir()/vocab/`.
"""

from __future__ import annotations

import contextlib
import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from core.models.weights import LanguageWeights
from core.paths import exclusive, unique_tmp

DEFAULT_K = 50
SIGNS = ("pos", "neg")


def check_neuron(weights: LanguageWeights, layer: int, index: int) -> None:
    """IndexError naming the bad value and the valid range."""
    if not 0 <= int(layer) < weights.n_layers:
        raise IndexError(f"layer {layer} out of range: valid layers are 0..{weights.n_layers - 1}")
    d_mlp = weights.down_proj[int(layer)].shape[1]
    if not 0 <= int(index) < d_mlp:
        raise IndexError(f"neuron {index} out of range for layer {layer}: valid indices are 0..{d_mlp - 1}")


def check_k(k: int, vocab: int) -> int:
    if not 1 <= int(k) <= vocab:
        raise ValueError(f"top-k {k} out of range: valid values are 1..{vocab}")
    return int(k)


@functools.lru_cache(maxsize=4)
def _token_strings(tokenizer) -> tuple[str, ...]:
    n = max(len(tokenizer), getattr(tokenizer, "vocab_size", 0) or 0)
    return tuple(tokenizer.batch_decode([[i] for i in range(n)]))


def token_strings(weights: LanguageWeights) -> list[str]:
    """Decoded string of every token id (e.g. ' fast'); ids past the tokenizer get '<id N>'."""
    strings = list(_token_strings(weights.tokenizer))
    vocab = weights.unembed.shape[0]
    return strings[:vocab] + [f"<id {i}>" for i in range(len(strings), vocab)]


def _unembed(weights: LanguageWeights, final_norm: bool) -> torch.Tensor:
    # U @ (g * w) == (U * g) @ w: scale the unembedding once instead of every layer.
    u = weights.unembed.detach().float().cpu()
    return u * weights.final_norm.detach().float().cpu()[None, :] if final_norm else u


def project_neuron(weights: LanguageWeights, layer: int, index: int, k: int = DEFAULT_K,
                   final_norm: bool = True) -> dict[str, list[dict]]:
    """Top-k tokens of one value vector, both signs, computed directly (one GEMV)."""
    check_neuron(weights, layer, index)
    k = check_k(k, weights.unembed.shape[0])
    w = weights.down_proj[int(layer)][:, int(index)].detach().float().cpu()
    logits = _unembed(weights, final_norm) @ w
    strings = token_strings(weights)
    out = {}
    for sign, largest in (("pos", True), ("neg", False)):
        vals, ids = _ties_by_id(*logits[None].topk(k, largest=largest), largest)
        out[sign] = [{"token": strings[i], "id": int(i), "score": float(v)} for v, i in zip(vals[0], ids[0])]
    return out


def topk_rows(a: torch.Tensor, u: torch.Tensor, k: int, rows: int = 512, block: int = 32,
              buf: torch.Tensor | None = None):
    """Exact top-k of both signs of each row of `a @ u.T`, `rows` rows of the product at a time, into
    `buf` ([>= rows, vocab]; reused across calls, it saves the page faults of a fresh 100 MB output,
    measured at 15-80 % of the GEMM's own time here).

    A topk over every full row costs about half the GEMM on this CPU (it is memory-bound), so it runs
    on a few candidates instead: each row is cut into blocks of `block` columns, and the k blocks with
    the largest maxima hold the row's top k (an entry of any other block is beaten by k block maxima,
    each a different entry). One amax (amin) pass gives the block maxima (minima), a topk over those
    picks k blocks per sign, and a topk over their k*block gathered entries finishes. Columns past the
    last whole block are always candidates.
    Returns (pos_vals, pos_ids, neg_vals, neg_ids), each [rows, k], best first; equal scores lowest id
    first."""
    n, vocab = a.shape[0], u.shape[0]
    nb = vocab // block
    if nb < 2 * k:  # too few blocks to filter anything out: plain topk
        s = a @ u.T
        return (*_ties_by_id(*s.topk(k, dim=1), True), *_ties_by_id(*s.topk(k, dim=1, largest=False), False))
    whole = nb * block
    offsets = torch.arange(block)
    out = []
    if buf is None or buf.shape[0] < min(rows, n) or buf.shape[1] != vocab:
        buf = torch.empty(min(rows, n), vocab)
    for lo in range(0, n, rows):
        r = min(rows, n - lo)
        s = torch.matmul(a[lo : lo + r], u.T, out=buf[:r])
        # A view. Separate amax and amin: one aminmax pass measured 2x slower than both together.
        blocks = s.view(r, nb, block) if whole == vocab else s[:, :whole].unfold(1, block, block)
        part = []
        for largest in (True, False):
            bm = blocks.amax(-1) if largest else blocks.amin(-1)
            bi = bm.topk(k, dim=1, largest=largest, sorted=False).indices
            cand = blocks.gather(1, bi[:, :, None].expand(r, k, block)).view(r, k * block)
            cols = (bi[:, :, None] * block + offsets).view(r, k * block)
            if whole < vocab:
                cand = torch.cat([cand, s[:, whole:]], 1)
                cols = torch.cat([cols, torch.arange(whole, vocab).expand(r, -1)], 1)
            v, ci = cand.topk(k, dim=1, largest=largest)
            part += _ties_by_id(v, cols.gather(1, ci), largest)
        out.append(part)
    return tuple(torch.cat([p[i] for p in out]) for i in range(4))


def _ties_by_id(vals, ids, largest):
    """Sort top-k results by score, equal scores (exact ties occur: e.g. tokens with equal embedding
    rows) by id, so that the order does not depend on how topk was split up."""
    by_id = ids.argsort(dim=1)
    vals, ids = vals.gather(1, by_id), ids.gather(1, by_id)
    by_score = vals.argsort(dim=1, descending=largest, stable=True)
    return vals.gather(1, by_score), ids.gather(1, by_score)


@dataclass
class VocabProjection:
    """Top-k projections of all value vectors. ids/scores[sign] are [n_layers, d_mlp, k]."""

    ids: dict[str, np.ndarray]
    scores: dict[str, np.ndarray]
    final_norm: bool
    fingerprint: str
    strings: list[str]

    @property
    def k(self) -> int:
        return self.ids["pos"].shape[2]

    @property
    def n_layers(self) -> int:
        return self.ids["pos"].shape[0]

    def top(self, layer: int, index: int, sign: str = "pos", k: int | None = None) -> list[dict]:
        if sign not in SIGNS:
            raise ValueError(f"sign {sign!r} unknown: use one of {', '.join(SIGNS)}")
        k = self.k if k is None else k
        if not 1 <= k <= self.k:
            raise ValueError(f"top-k {k} out of range: this projection holds 1..{self.k}")
        ids, sc = self.ids[sign][layer, index, :k], self.scores[sign][layer, index, :k]
        return [{"token": self.strings[i], "id": int(i), "score": float(s)} for i, s in zip(ids, sc)]


def project_matrix(weights: LanguageWeights, vectors: list[torch.Tensor], k: int = DEFAULT_K,
                   final_norm: bool = True, progress: bool = True, desc: str = "vocab projection",
                   rows: int = 512) -> dict[str, np.ndarray]:
    """Top-k of both signs for each column of each [d_model, n] matrix in `vectors` (one per layer)."""
    from tqdm import tqdm

    from core.progress import report

    u = _unembed(weights, final_norm)
    k = check_k(k, u.shape[0])
    res = {f"{s}_{f}": [] for s in SIGNS for f in ("ids", "scores")}
    n_max = max((m.shape[1] for m in vectors), default=1)
    buf = torch.empty(min(rows, n_max), u.shape[0])  # one product buffer for every layer (see topk_rows)
    with torch.inference_mode():
        report(desc, 0, len(vectors))
        for i, m in enumerate(tqdm(vectors, desc=desc, unit="layer", disable=not progress)):
            pv, pi, nv, ni = topk_rows(m.detach().float().cpu().T.contiguous(), u, k, rows, buf=buf)
            for name, t in (("pos_scores", pv), ("pos_ids", pi), ("neg_scores", nv), ("neg_ids", ni)):
                res[name].append(t.numpy().astype(np.int32 if name.endswith("ids") else np.float32))
            report(desc, i + 1, len(vectors))
    return {name: np.stack(v) for name, v in res.items()}


def cache_path(fingerprint: str, final_norm: bool, k: int, root: Path | None = None) -> Path:
    from core.paths import cache_dir

    root = Path(root) if root is not None else cache_dir()
    return root / "vocab" / f"{fingerprint}-{'norm' if final_norm else 'raw'}-k{k}.npz"


def _cached(path: Path, fp: str, final_norm: bool, k: int) -> dict | None:
    """The arrays of a cached table with k or more tokens per side (cut to k), else None."""
    if not path.parent.is_dir():
        return None
    found = sorted(path.parent.glob(f"{fp}-{'norm' if final_norm else 'raw'}-k*.npz"),
                   key=lambda p: int(p.stem.rsplit("-k", 1)[1]))
    for p in found:
        if int(p.stem.rsplit("-k", 1)[1]) >= k:
            with np.load(p) as z:
                return {n: z[n][:, :, :k] for n in z.files}
    return None


def project_all(weights: LanguageWeights, k: int = DEFAULT_K, final_norm: bool = True,
                cache: bool = True, progress: bool = True, root: Path | None = None) -> VocabProjection:
    """Top-k projections of every value vector, loaded from the on-disk cache when present
    (a cached table with a larger k serves any smaller k)."""
    k = check_k(k, weights.unembed.shape[0])
    fp = weights.fingerprint()
    path = cache_path(fp, final_norm, k, root)
    arrays = _cached(path, fp, final_norm, k) if cache else None
    if arrays is None:
        with exclusive(path.with_suffix(".lock")) if cache else contextlib.nullcontext():
            # a second caller (another tab, the vocabulary panel, another process) waited: read what it built
            arrays = _cached(path, fp, final_norm, k) if cache else None
            if arrays is None:
                arrays = project_matrix(weights, weights.down_proj, k, final_norm, progress,
                                        desc="vocabulary projection (first use on this model, then cached)")
                if cache:
                    tmp = unique_tmp(path)
                    np.savez(tmp, **arrays)
                    tmp.replace(path)
    return VocabProjection(
        ids={s: arrays[f"{s}_ids"] for s in SIGNS},
        scores={s: arrays[f"{s}_scores"] for s in SIGNS},
        final_norm=final_norm, fingerprint=fp, strings=token_strings(weights),
    )
