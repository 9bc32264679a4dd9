"""Reading what users hand us (checkpoint dirs, SAE dirs, vector files): one error type that names the
path and what is wrong, raised before any library gets to fail on it with a long traceback.

The CLI prints a LoadError as one line (`vlalens CMD: error: ...`) and exits non-zero; nothing has been
written by then, because every loader checks its files before it builds anything.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

# owner/name, as the Hugging Face hub spells repo ids (a string that is not an existing path).
HUB_ID = re.compile(r"[A-Za-z0-9][\w.-]*/[\w.-]+")


class LoadError(ValueError):
    """A file or directory that cannot be loaded; the message is one line naming it and the problem."""


def existing_dir(path: str | Path, what: str = "checkpoint") -> Path:
    """`path` as a directory, or LoadError: no such directory / not a directory."""
    p = Path(path).expanduser()
    if not p.exists():
        raise LoadError(f"{what} {str(path)!r}: no such directory")
    if not p.is_dir():
        raise LoadError(f"{what} {str(path)!r}: not a directory")
    return p


def read_json(path: Path, what: str = "file") -> dict:
    """A JSON object from `path`, or LoadError naming the file (missing, unreadable, not JSON)."""
    if not path.is_file():
        raise LoadError(f"{what} {path}: missing")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise LoadError(f"corrupt {what} {path}: {first_line(e)}") from None
    if not isinstance(data, dict):
        raise LoadError(f"corrupt {what} {path}: expected a JSON object, got {type(data).__name__}")
    return data


def check_safetensors(path: Path, what: str = "weights file", keys: tuple[str, ...] = ()) -> None:
    """LoadError unless `path` is a readable safetensors file (its header parses and covers the file)
    holding `keys`. Reading the header costs microseconds; the tensors are not read."""
    from safetensors import safe_open

    if not path.is_file():
        raise LoadError(f"{what} {path}: missing")
    try:
        with safe_open(str(path), framework="pt") as f:
            have = set(f.keys())
    except Exception as e:  # safetensors raises its own SafetensorError (and OSError) for bad files
        raise LoadError(f"corrupt {what} {path}: {first_line(e)}") from None
    missing = [k for k in keys if k not in have]
    if missing:
        raise LoadError(f"corrupt {what} {path}: no tensor {missing[0]!r} (has {sorted(have)[:5]})")


def check_weight_files(root: Path, what: str = "weights file") -> list[Path]:
    """Every *.safetensors file in `root` checked; LoadError if there is none or one is corrupt."""
    files = sorted(root.glob("*.safetensors"))
    if not files:
        raise LoadError(f"{root}: not a checkpoint (no *.safetensors weights file)")
    for f in files:
        check_safetensors(f, what)
    return files


def hub_error(name: str, error: BaseException) -> LoadError | None:
    """A one-line LoadError for a failed hub download (no network, not found), else None."""
    chain, e = [], error
    while e is not None and len(chain) < 20:
        chain.append(e)
        e = e.__cause__ or e.__context__
    names = {type(c).__name__ for c in chain}
    if names & {"RepositoryNotFoundError", "GatedRepoError", "RevisionNotFoundError", "EntryNotFoundError",
                "HFValidationError"}:
        return LoadError(f"cannot download {name!r}: not found on the Hugging Face hub (nor a local directory)")
    if names & {"LocalEntryNotFoundError", "OfflineModeIsEnabled", "ConnectionError", "NameResolutionError",
                "MaxRetryError", "gaierror", "Timeout", "ReadTimeout", "ConnectTimeout"}:
        return LoadError(f"cannot download {name!r}: no network (or HF_HUB_OFFLINE is set) and not in the local "
                         f"hub cache (nor a local directory)")
    return None


def shape_error(path: Path, error: BaseException) -> LoadError | None:
    """A one-line LoadError for a well-formed weights file whose tensors do not fit the model its config
    builds (torch's "size mismatch for NAME: ..." from load_state_dict), else None."""
    lines = [ln.strip() for ln in str(error).splitlines() if "size mismatch" in ln]
    return LoadError(f"weights file {path} does not fit its config: {lines[0]}") if lines else None


def first_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return text[0] if text else type(e).__name__
