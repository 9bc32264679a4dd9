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


@pytest.fixture(scope="session")
def demo(tmp_path_factory):
    """One scripted demonstration (1-3 min), recorded once per test process for the recording and the training tests (slow ones: make test-all)."""
    from core.training.demos import record

    root = tmp_path_factory.mktemp("demo") / "dataset"
    # The shipped checkpoint's 14-D state (privileged offsets), so its frames also feed embedded_model.
    ds, stats = record(root, "libero_object", 0, episodes=1, seed=0, image_stride=8, inits=range(3, 4), noise=0.2,
                       objects=["milk_1"], environment_state=True)
    return root, ds, stats
