"""What a result was computed with: the exact weights (SHA-256 of the files loaded), library versions,
torch's thread count and the CPU. Stored in every results row and export manifest, because a steered
closed-loop rollout is bit-identical only when all of these match (see README, "What is deterministic").

    provenance(model, steers) -> {policy_sha256, sae_sha256, vector_sha256, torch_version, lerobot_version,
                                  sae_lens_version, mujoco_version, torch_threads, cpu_model}

sae_sha256 / vector_sha256 are "" when no steer uses an SAE / a vector; several SAE steers give the
hashes joined with ";" in spec order. The hashes are core.hashes' (cached per file version), the ones a
direction file records too.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from core.hashes import policy_sha256, sha256_file

FIELDS = ("policy_sha256", "sae_sha256", "vector_sha256", "torch_version", "lerobot_version", "sae_lens_version",
          "mujoco_version", "torch_threads", "cpu_model")
# Fields that must agree for two results to be comparable bit for bit (the report warns on a mix).
PACKAGES = {"torch_version": "torch", "lerobot_version": "lerobot", "sae_lens_version": "sae-lens",
            "mujoco_version": "mujoco"}


@lru_cache(maxsize=1)
def cpu_model() -> str:
    """/proc/cpuinfo's model name (platform.processor() where there is no /proc)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or platform.machine()


@lru_cache(maxsize=1)
def versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for key, pkg in PACKAGES.items():
        try:
            out[key] = version(pkg)
        except PackageNotFoundError:
            out[key] = ""
    return out


def steer_files(steers) -> tuple[list[Path], list[Path]]:
    """(SAE weight files, vector files) the steers of a spec read (`Steer.files`), in spec order."""
    from core.steering.spec import as_steers

    steers = as_steers(steers)
    saes, vectors = [], []
    for s in steers:
        f = s.files()
        saes += f.get("sae", [])
        vectors += f.get("vector", [])
    return saes, vectors


def provenance(model, steers=(), threads: int | None = None) -> dict[str, str]:
    """The provenance fields (all strings) of a result computed by `model` under `steers` (spec or list).
    A file that cannot be resolved (a bad spec, a hub model never cached) leaves its hash empty: the
    row records the failure elsewhere and must still be written."""
    import torch

    out = dict.fromkeys(FIELDS, "")
    try:
        out["policy_sha256"] = policy_sha256(model)
    except (OSError, RuntimeError, ValueError):
        pass
    try:
        saes, vectors = steer_files(steers)
        out["sae_sha256"] = ";".join(sha256_file(p) for p in saes)
        out["vector_sha256"] = ";".join(sha256_file(p) for p in vectors)
    except (OSError, ValueError, KeyError, IndexError):
        pass
    out.update(versions())
    out["torch_threads"] = str(threads if threads is not None else torch.get_num_threads())
    out["cpu_model"] = cpu_model()
    return out


def short(prov: dict) -> str:
    """One line for headers: hashes cut to 12 hex digits."""
    def cut(v):
        return ";".join(x[:12] for x in str(v).split(";")) if v else "—"

    return (f"policy {cut(prov.get('policy_sha256'))}, SAE {cut(prov.get('sae_sha256'))}, vector "
            f"{cut(prov.get('vector_sha256'))}; torch {prov.get('torch_version')}, lerobot {prov.get('lerobot_version')}, "
            f"sae-lens {prov.get('sae_lens_version')}, mujoco {prov.get('mujoco_version')}; "
            f"{prov.get('torch_threads')} torch thread(s); CPU {prov.get('cpu_model')}")
