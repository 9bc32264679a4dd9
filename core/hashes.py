"""SHA-256 of the files a result depends on: any file, and the weights a model was loaded from. It sits below
every layer because a direction file (core.analysis) and a results row (core.experiments) hash the same way.

Hashes are cached per (path, mtime, size): a sweep hashes each file once per worker, not once per row.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path


@lru_cache(maxsize=64)
def _sha256_cached(path: str, mtime_ns: int, size: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def sha256_file(path: str | Path) -> str:
    """SHA-256 of a file, recomputed only when its mtime or size changes."""
    st = Path(path).stat()
    return _sha256_cached(str(Path(path).resolve()), st.st_mtime_ns, st.st_size)


def policy_weights(model) -> Path | None:
    """The weights file the model was loaded from (`info.weights_file`, set by core.models.load_model: the
    assembled embedded checkpoint, whose dir name carries the hash of assets/embedded, a checkpoint dir's
    model.safetensors, or the hub cache's copy); None for a model built in memory."""
    w = getattr(getattr(model, "info", None), "weights_file", "")
    return Path(w) if w else None


def policy_sha256(model) -> str:
    """SHA-256 of the model's weights file; "" for a model built in memory or whose file is gone."""
    w = policy_weights(model)
    return sha256_file(w) if w is not None and w.exists() else ""
