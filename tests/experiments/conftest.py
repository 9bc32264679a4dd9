"""A LIBERO sim for the tiny checkpoint, shared by the compare and export tests (env creation costs
~20 s). Built in the test's main thread: only main-thread tests may step or render it."""

import pytest

from exptest_helpers import sha256


@pytest.fixture(scope="session")
def tiny_sim(tiny_model, libero_assets):
    from core.sim.libero import policy_sim

    s = policy_sim(tiny_model.info, "libero_object", 0, 0, seed=0)
    yield s
    s.close()


@pytest.fixture(scope="session")
def own_sae_files(tmp_path_factory):
    """The shipped L16 SAE and the open_close vector copied into a tmp dir with one weight each moved by
    0.1 %: files no other dir holds, so a provenance hash of the shipped ones (or of any other) is caught.
    Returns dict(sae=DIR, vector=FILE, sae_sha256=..., vector_sha256=...)."""
    import shutil
    from pathlib import Path

    from safetensors import safe_open
    from safetensors.torch import save_file

    assets = Path(__file__).resolve().parents[2] / "assets" / "sae"
    root = tmp_path_factory.mktemp("own_sae")
    sae = shutil.copytree(assets / "smolvla135-L16-topk4096", root / "sae")

    def nudge(src, dst):
        with safe_open(str(src), framework="pt") as f:
            tensors, meta = {k: f.get_tensor(k) for k in f.keys()}, f.metadata()
        t = tensors[sorted(tensors)[0]].view(-1)
        t[t.abs().argmax()] *= 1.001
        save_file(tensors, str(dst), metadata=meta)
        assert sha256(dst) != sha256(src)

    nudge(assets / "smolvla135-L16-topk4096" / "sae_weights.safetensors", sae / "sae_weights.safetensors")
    vector = root / "open_close.safetensors"
    nudge(assets / "vectors" / "open_close.safetensors", vector)
    return dict(sae=sae, vector=vector, sae_sha256=sha256(sae / "sae_weights.safetensors"),
                vector_sha256=sha256(vector))
