"""Real small components for the SAE tests: a tiny random LLaMA VLA and SAE Lens SAEs built to its width."""

import pytest


from saetest_helpers import make_sae  # noqa: E402


@pytest.fixture(scope="session")
def tiny_llama():
    from core.models.llama_vla import tiny_llama_vla

    return tiny_llama_vla(hidden=64, layers=4)


@pytest.fixture(scope="session")
def tiny_sae_dir(tmp_path_factory, tiny_llama):
    path = tmp_path_factory.mktemp("sae") / "tiny-L1"
    make_sae(tiny_llama.info.d_model).save_model(path)
    return path
