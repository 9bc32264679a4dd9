"""Where VLA Lens keeps things: the repository's shipped assets and the user's cache.

The cache (`VLALENS_CACHE`, default ~/.cache/vlalens) holds everything built at first use: converted
SmolLM2 weights, the assembled embedded checkpoint, vocabulary projections, decimated scene meshes,
user-trained SAEs. Nothing in it is tracked by git.
"""

from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ASSETS = REPO / "assets"


def cache_dir(*parts: str) -> Path:
    """The cache root (or a folder under it), created on first use."""
    root = Path(os.environ.get("VLALENS_CACHE", Path.home() / ".cache" / "vlalens")).joinpath(*parts)
    root.mkdir(parents=True, exist_ok=True)
    return root
