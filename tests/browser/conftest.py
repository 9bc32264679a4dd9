"""The dashboard in-process on a free port (real embedded model, real LIBERO sim, small face budget)
and Debian's Chromium driven by Playwright. Playwright's own browser download cannot work here."""

import time
from pathlib import Path

import pytest

from app.headless import CHROMIUM, CHROMIUM_ARGS, free_port

ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts"


@pytest.fixture(scope="session")
def dashboard(embedded_model, embedded_vocab, libero_assets):
    from app.server import Dashboard

    app = Dashboard(embedded_model, port=free_port(), steps=24, face_budget=8000, export_dir=ARTIFACTS / "export")
    t0 = time.time()
    while "ready" not in app.controls.status.content:
        assert time.time() - t0 < 240, app.controls.status.content
        time.sleep(0.5)
    yield app
    app.close()


@pytest.fixture(scope="session")
def browser(browser_pieces):
    from playwright import sync_api

    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


VIEWPORT = {"width": 1400, "height": 900}  # a laptop screen: the three panel columns and the 3D view


def _open_page(browser, dashboard, query: str = "", viewport=None, timeout_s: float = 60):
    pg = browser.new_page(viewport=viewport or VIEWPORT)
    pg.goto(f"http://127.0.0.1:{dashboard.server.get_port()}/{query}")
    pg.get_by_role("button", name="run", exact=True).wait_for(timeout=timeout_s * 1000)
    return pg


@pytest.fixture
def open_page(browser, dashboard):
    """open_page(query="", viewport=None, timeout_s=60) -> another tab on the dashboard (the caller closes it)."""
    return lambda query="", **kw: _open_page(browser, dashboard, query, **kw)


@pytest.fixture
def page(browser, dashboard):
    pg = _open_page(browser, dashboard)
    pg.set_default_timeout(90_000)  # SwiftShader: the first frames keep the page's main thread busy
    pg.locator("canvas").first.wait_for()
    yield pg
    pg.close()
