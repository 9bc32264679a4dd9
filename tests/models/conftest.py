"""A tiny random LlamaVLA saved as a checkpoint dir and loaded back through load_model, as a real one is."""

import pytest


@pytest.fixture(scope="session")
def tiny_llama_vla_dir(tmp_path_factory):
    from core.models.llama_vla import save_llama_vla, tiny_llama_vla

    return save_llama_vla(tiny_llama_vla(hidden=64, layers=4), tmp_path_factory.mktemp("llama_vla") / "checkpoint")


@pytest.fixture(scope="session")
def tiny_llama_vla_model(tiny_llama_vla_dir):
    from core.models import load_model

    return load_model(str(tiny_llama_vla_dir), device="cpu")
