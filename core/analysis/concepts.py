"""Concept search over value-vector projections, and matched random controls.

A (layer, neuron, sign) side is scored against a concept's keyword set (assets/keywords.yaml) by
its top-30 tokens: every distinct keyword word w found there adds 1 / (1 + rank(w) / 10), with
rank(w) the 0-based rank of its first token (" fast" and "Fast" are one word, counted once). So
several different concept words beat one word repeated in case/space variants, and earlier ranks
weigh more (rank 0 -> 1.0, rank 10 -> 0.5, rank 29 -> 0.26).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from core.analysis.vocab import SIGNS, VocabProjection
from core.models.names import NeuronRef
from core.paths import ASSETS

KEYWORDS_PATH = ASSETS / "keywords.yaml"
TOP_N = 30  # tokens per side that count, as in the seed paper
SIGN = {"pos": 1, "neg": -1}  # a value vector side -> NeuronRef.sign


def normalize(token: str) -> str:
    return token.strip().lower()


def load_keywords(path: str | Path | None = None) -> dict[str, list[str]]:
    return dict(_load_keywords(str(path or KEYWORDS_PATH)))


@lru_cache(maxsize=4)
def _load_keywords(path: str) -> tuple:
    import yaml

    data = yaml.safe_load(Path(path).read_text()) or {}
    if not isinstance(data, dict) or not all(isinstance(v, list) for v in data.values()):
        raise ValueError(f"{path}: expected a mapping concept -> list of words")
    return tuple((str(c), [normalize(str(w)) for w in ws]) for c, ws in data.items())


def concept_words(concept: str, keywords: dict[str, list[str]] | None = None) -> list[str]:
    keywords = load_keywords() if keywords is None else keywords
    if concept not in keywords:
        raise ValueError(f"unknown concept {concept!r}: known concepts are {', '.join(sorted(keywords))}")
    return list(dict.fromkeys(keywords[concept]))


@dataclass
class Hit:
    neuron: NeuronRef
    score: float
    tokens: list[str]  # the side's top-30 tokens, best first
    words: list[str]  # the distinct keyword words found there

    def to_json(self) -> dict:
        n = self.neuron
        return {"ref": str(n), "layer": n.layer, "neuron": n.index, "sign": "-" if n.sign < 0 else "+",
                "score": round(self.score, 4),
                "tokens": self.tokens}


def parse_layer_range(text: str | tuple | None, n_layers: int) -> tuple[int, int]:
    """'A-B' or 'A' (inclusive) or a (a, b) tuple -> (a, b), checked against the model's layers."""
    if text is None:
        return 0, n_layers - 1
    if isinstance(text, str):
        parts = text.split("-")
        try:
            a, b = (int(parts[0]), int(parts[-1])) if len(parts) <= 2 else (None, None)
        except ValueError:
            a = b = None
        if a is None:
            raise ValueError(f"layer range {text!r} not understood: use A-B, e.g. 21-26")
    else:
        a, b = (int(x) for x in text)
    if not 0 <= a <= b < n_layers:
        raise ValueError(f"layer range {a}-{b} invalid: layers are 0..{n_layers - 1}, with A <= B")
    return a, b


def concept_scores(proj: VocabProjection, words: list[str], top_n: int = TOP_N) -> dict[str, np.ndarray]:
    """Score per sign, [n_layers, d_mlp] (see module doc)."""
    index = {w: j for j, w in enumerate(words)}
    tok2word = np.array([index.get(normalize(s), -1) for s in proj.strings], dtype=np.int32)
    out = {}
    for sign in SIGNS:
        hits = tok2word[proj.ids[sign][:, :, :top_n]]  # [L, N, top_n], -1 = no keyword
        score = np.zeros(hits.shape[:2])
        for j in range(len(words)):
            m = hits == j
            score += m.any(-1) / (1.0 + m.argmax(-1) / 10.0)
        out[sign] = score
    return out


def search(proj: VocabProjection, concept: str, layers=None, top: int = 10,
           keywords: dict[str, list[str]] | None = None) -> list[Hit]:
    """The `top` best-scoring (layer, neuron, sign) sides for a concept within a layer range."""
    words = concept_words(concept, keywords)
    a, b = parse_layer_range(layers, proj.n_layers)
    if top < 1:
        raise ValueError(f"--top {top} invalid: must be >= 1")
    scores = concept_scores(proj, words)
    cands = []
    for sign in SIGNS:
        s = scores[sign][a : b + 1]
        for l, i in zip(*np.nonzero(s > 0)):
            cands.append((-s[l, i], a + int(l), int(i), sign))
    cands.sort()  # score desc, then layer, index, sign: deterministic
    hits = []
    for neg_score, layer, idx, sign in cands[:top]:
        toks = [t["token"] for t in proj.top(layer, idx, sign, min(TOP_N, proj.k))]
        found = [w for w in dict.fromkeys(normalize(t) for t in toks) if w in set(words)]
        hits.append(Hit(NeuronRef(layer, idx, sign=SIGN[sign]), float(-neg_score), toks, found))
    return hits


def cluster(proj: VocabProjection, concept: str, k: int = 5, layers=(21, 26),
            keywords: dict[str, list[str]] | None = None) -> list[NeuronRef]:
    """Top-k neurons for a concept across a layer range (seed paper: top-5 'fast' over L21-26).
    A neuron enters once, with its better-scoring sign."""
    out, seen = [], set()
    for h in search(proj, concept, layers, top=2 * k + 2, keywords=keywords):
        if (h.neuron.layer, h.neuron.index) not in seen:
            seen.add((h.neuron.layer, h.neuron.index))
            out.append(h.neuron)
    return out[:k]


def matched_random(cluster: list[NeuronRef], d_mlp: int, seed: int = 0, draws: int = 20,
                   n_layers: int | None = None) -> list[list[NeuronRef]]:
    """`draws` random clusters with the cluster's count (and signs) per layer, each drawn
    independently from np.random.default_rng([seed, draw]), never containing the cluster's own
    neurons. Draw i does not depend on how many draws are asked for."""
    if draws < 1:
        raise ValueError(f"draws {draws} invalid: must be >= 1")
    by_layer: dict[int, list[NeuronRef]] = {}
    for n in cluster:
        if n_layers is not None and not 0 <= n.layer < n_layers:
            raise IndexError(f"layer {n.layer} of {n} out of range: valid layers are 0..{n_layers - 1}")
        if not 0 <= n.index < d_mlp:
            raise IndexError(f"neuron {n} out of range: valid indices are 0..{d_mlp - 1}")
        by_layer.setdefault(n.layer, []).append(n)
    pools = {}
    for layer, ns in by_layer.items():
        own = {n.index for n in ns}
        pools[layer] = np.array([i for i in range(d_mlp) if i not in own])
        if len(pools[layer]) < len(ns):
            raise ValueError(f"layer {layer}: cannot draw {len(ns)} neurons from the {len(pools[layer])} left")
    out = []
    for d in range(draws):
        rng = np.random.default_rng([seed, d])
        drawn = []
        for layer in sorted(by_layer):
            picks = rng.choice(pools[layer], size=len(by_layer[layer]), replace=False)
            drawn += [NeuronRef(layer, int(i), sign=n.sign) for i, n in zip(sorted(picks), by_layer[layer])]
        out.append(drawn)
    return out
