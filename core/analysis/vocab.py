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

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from core.models.weights import LanguageWeights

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
        vals, ids = logits.topk(k, largest=largest)
        out[sign] = [{"token": strings[i], "id": int(i), "score": float(v)} for v, i in zip(vals, ids)]
    return out


def topk_rows(a: torch.Tensor, u: torch.Tensor, k: int, chunk: int = 8192, sample: int = 4096):
    """Exact top-k of both signs of each row of `a @ u.T`, chunked over the vocabulary.

    Running topk on every chunk costs as much as half the GEMM on this CPU, so: a GEMM on a strided
    sample of the vocabulary gives per-row thresholds that ~3k entries of the full row pass; each
    chunk then keeps only entries beyond them (compare + nonzero), and one topk on the few
    survivors finishes. Rows where fewer than k entries passed (rare) are redone exactly.
    Returns (pos_vals, pos_ids, neg_vals, neg_ids), each [rows, k], best first."""
    rows, vocab = a.shape[0], u.shape[0]
    if vocab <= max(chunk, 4 * k):  # small vocabulary: plain topk
        s = a @ u.T
        return (*s.topk(k, dim=1), *s.topk(k, dim=1, largest=False))
    step = max(1, vocab // sample)
    s = a @ u[::step].T
    ks = min(s.shape[1], -(-3 * k // step))
    thr_pos = s.topk(ks, dim=1, sorted=False).values.min(1, keepdim=True).values
    thr_neg = s.topk(ks, dim=1, largest=False, sorted=False).values.max(1, keepdim=True).values
    rr, cc, vv = [], [], []
    for lo in range(0, vocab, chunk):
        s = a @ u[lo : lo + chunk].T
        r, c = ((s > thr_pos) | (s < thr_neg)).nonzero(as_tuple=True)
        rr.append(r), cc.append(c + lo), vv.append(s[r, c])
    r, c, v = torch.cat(rr), torch.cat(cc), torch.cat(vv)
    out = []
    for largest, keep in ((True, v > thr_pos[r, 0]), (False, v < thr_neg[r, 0])):
        vals, ids, short = _merge_topk(v[keep], c[keep], r[keep], rows, k, largest)
        if len(short):  # thresholds too tight for these rows: exact recompute
            vals[short], ids[short] = (a[short] @ u.T).topk(k, dim=1, largest=largest)
        out += [vals, ids]
    return tuple(out)


def _merge_topk(vals, cols, rows_of, n_rows, k, largest):
    """Per-row top-k of ragged (row, col, value) candidates: pad into a dense matrix, then topk.
    Also returns the rows with fewer than k candidates."""
    by_row = torch.argsort(rows_of, stable=True)
    vals, cols, rows_of = vals[by_row], cols[by_row], rows_of[by_row]
    counts = torch.bincount(rows_of, minlength=n_rows)
    starts = torch.cumsum(counts, 0) - counts
    pos = torch.arange(len(vals)) - starts[rows_of]
    width = max(k, int(counts.max()))
    dv = torch.full((n_rows, width), float("-inf") if largest else float("inf"))
    dc = torch.zeros((n_rows, width), dtype=torch.long)
    dv[rows_of, pos] = vals
    dc[rows_of, pos] = cols
    v, j = dv.topk(k, dim=1, largest=largest)
    return v, dc.gather(1, j), torch.nonzero(counts < k).flatten()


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
                   chunk: int = 8192) -> dict[str, np.ndarray]:
    """Top-k of both signs for each column of each [d_model, n] matrix in `vectors` (one per layer)."""
    from tqdm import tqdm

    u = _unembed(weights, final_norm)
    k = check_k(k, u.shape[0])
    res = {f"{s}_{f}": [] for s in SIGNS for f in ("ids", "scores")}
    with torch.inference_mode():
        for m in tqdm(vectors, desc=desc, unit="layer", disable=not progress):
            pv, pi, nv, ni = topk_rows(m.detach().float().cpu().T.contiguous(), u, k, chunk)
            for name, t in (("pos_scores", pv), ("pos_ids", pi), ("neg_scores", nv), ("neg_ids", ni)):
                res[name].append(t.numpy().astype(np.int32 if name.endswith("ids") else np.float32))
    return {name: np.stack(v) for name, v in res.items()}


def cache_path(fingerprint: str, final_norm: bool, k: int, root: Path | None = None) -> Path:
    from core.paths import cache_dir

    root = Path(root) if root is not None else cache_dir()
    return root / "vocab" / f"{fingerprint}-{'norm' if final_norm else 'raw'}-k{k}.npz"


def project_all(weights: LanguageWeights, k: int = DEFAULT_K, final_norm: bool = True,
                cache: bool = True, progress: bool = True, root: Path | None = None) -> VocabProjection:
    """Top-k projections of every value vector, loaded from the on-disk cache when present
    (a cached table with a larger k serves any smaller k)."""
    k = check_k(k, weights.unembed.shape[0])
    fp = weights.fingerprint()
    path = cache_path(fp, final_norm, k, root)
    arrays = None
    if cache:
        found = sorted(path.parent.glob(f"{fp}-{'norm' if final_norm else 'raw'}-k*.npz"),
                       key=lambda p: int(p.stem.rsplit("-k", 1)[1]))
        for p in found:
            if int(p.stem.rsplit("-k", 1)[1]) >= k:
                with np.load(p) as z:
                    arrays = {n: z[n][:, :, :k] for n in z.files}
                break
    if arrays is None:
        arrays = project_matrix(weights, weights.down_proj, k, final_norm, progress)
        if cache:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.stem + ".tmp.npz")  # atomic: parallel readers never see half a file
            np.savez(tmp, **arrays)
            tmp.replace(path)
    return VocabProjection(
        ids={s: arrays[f"{s}_ids"] for s in SIGNS},
        scores={s: arrays[f"{s}_scores"] for s in SIGNS},
        final_norm=final_norm, fingerprint=fp, strings=token_strings(weights),
    )
