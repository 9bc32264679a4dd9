"""A real LIBERO sim shared by the app tests (built once: env creation takes ~20 s). Built in the
test's main thread, so only main-thread tests may step it; the worker tests build their own."""

import pytest


@pytest.fixture(scope="session")
def libero_sim(libero_assets):
    from core.sim.libero import LiberoSim

    sim = LiberoSim("libero_object", 0, 0, 0, image_size=64, cameras=("image",))
    yield sim
    sim.close()
