"""Helpers shared by the experiment tests (a uniquely named module: tests/ dirs are not packages)."""


def sha256(path) -> str:
    """The digest a provenance field must hold, computed here (not with core's cached sha256_file)."""
    import hashlib

    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def cpu_model_name() -> str:
    """The CPU's model name as lscpu reports it (not as core's provenance reads /proc/cpuinfo)."""
    import os
    import subprocess

    out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True,
                         env={**os.environ, "LC_ALL": "C"}).stdout
    return next(ln.split(":", 1)[1].strip() for ln in out.splitlines() if ln.startswith("Model name:"))
