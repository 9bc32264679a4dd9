"""Where VLA Lens keeps things: the repository's shipped assets and the user's cache.

The cache (`VLALENS_CACHE`, default ~/.cache/vlalens) holds everything built at first use: converted
SmolLM2 weights, the assembled embedded checkpoint, vocabulary projections, decimated scene meshes,
user-trained SAEs. Nothing in it is tracked by git.
"""

from __future__ import annotations

import contextlib
import os
import threading
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ASSETS = REPO / "assets"


def cache_dir(*parts: str) -> Path:
    """The cache root (or a folder under it), created on first use."""
    root = Path(os.environ.get("VLALENS_CACHE", Path.home() / ".cache" / "vlalens")).joinpath(*parts)
    root.mkdir(parents=True, exist_ok=True)
    return root


@contextlib.contextmanager
def exclusive(lock: Path):
    """Hold an exclusive lock on `lock` (created if missing) for the block: processes and threads that would
    build the same cache entry (two sweep workers or test processes on a fresh machine) take turns."""
    import fcntl

    lock = Path(lock)
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(lock, "w") as f:  # one open file per caller: flock then also orders threads of one process
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def unique_tmp(path: Path) -> Path:
    """A name beside `path` that no other process or thread writes: write it, then `.replace(path)`, so a
    reader never sees half a file and two writers never write into one. Hidden (a leading dot), so a glob for
    the cache's entries never matches it; it keeps the suffix (np.savez would append one)."""
    path = Path(path)
    return path.with_name(f".{path.stem}.{os.getpid()}-{threading.get_ident()}.tmp{path.suffix}")


# While the dashboard is served beyond loopback (viser has no authentication), a spec's file paths
# (`sae=DIR`, a vector file) may point only into ASSETS and the cache: anyone who reaches the port types
# specs, and a path elsewhere would load whatever file that names. The server sets it; core's file
# resolution (core/sae/saes.py, core/sae/vector.py) checks it, so the CLI and the dashboard share one rule.
_confined = False


class PathNotAllowed(ValueError):
    """A spec path outside the asset and cache dirs while they are the only ones allowed."""


def is_loopback(host: str) -> bool:
    """Only this machine can reach `host`: 127.0.0.0/8, ::1 or "localhost" (any other name may resolve
    to a reachable address, and "" or 0.0.0.0 mean every interface)."""
    import ipaddress

    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip().strip("[]")).is_loopback
    except ValueError:
        return False


def check_host(host: str, allow_remote: bool) -> None:
    """viser has no authentication: a bind beyond loopback only when the user says so."""
    if not is_loopback(host) and not allow_remote:
        raise ValueError(f"--host {host}: beyond loopback anyone who reaches the port can drive the dashboard "
                         f"(no authentication); share it through an SSH tunnel (docs/sharing.md) or pass "
                         f"--allow-remote")


def confine_paths(on: bool = True) -> None:
    global _confined
    _confined = bool(on)


def paths_confined() -> bool:
    return _confined


def allowed_path(path: Path, what: str) -> Path:
    """`path` when spec paths are not confined or it lies under ASSETS or the cache; else PathNotAllowed."""
    if not _confined:
        return path
    real, roots = Path(path).resolve(), [ASSETS.resolve(), cache_dir().resolve()]
    if any(real.is_relative_to(r) for r in roots):
        return path
    raise PathNotAllowed(f"{what} {str(path)!r} is outside the dirs a remote dashboard may read: "
                         f"use one under {roots[0]} or {roots[1]}")
