"""The dashboard in a real (headless, software-WebGL) browser: load, 3D view, search, run, stop, tabs."""

import re
import time

import numpy as np

from pathlib import Path

# Screenshots go only to the ignored tests/artifacts/: tests never write tracked files. The README's
# screenshot is refreshed on purpose with `make screenshot` (scripts/screenshot.py).
ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts"


def _wait(pred, timeout=60.0, what="", got=None):
    t0 = time.time()
    while not pred():
        assert time.time() - t0 < timeout, f"timed out waiting for {what}" + (f" (got {got()!r})" if got else "")
        time.sleep(0.25)


def _metric_steps(page) -> int:
    el = page.locator("#vlalens-metrics")
    if el.count() == 0:
        return 0
    m = re.search(r"steps (\d+)", el.first.inner_text())
    return int(m.group(1)) if m else 0


def test_page_loads_and_3d_canvas_is_drawn(page, dashboard):
    from PIL import Image

    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.locator("canvas").first.wait_for(timeout=60_000)
    time.sleep(6)  # SwiftShader: a few seconds per frame for the first draws
    shot = ARTIFACTS / "dashboard_loaded.png"
    page.screenshot(path=str(shot))
    img = np.asarray(Image.open(shot).convert("L"), float)
    view = img[:, : int(img.shape[1] * 0.55)]  # the 3D area left of the control panel
    assert view.std() > 5, "3D view looks uniform (nothing drawn)"


def test_neuron_search_shows_tokens(page):
    page.get_by_role("tab", name="Analyse").click()
    page.get_by_role("button", name="search neurons").click()
    out = page.locator("#vlalens-vocab")
    out.wait_for(timeout=60_000)
    text = out.inner_text()
    assert "L25:1187 (+)" in text and "L25:1187 (−)" in text
    assert len(re.findall(r"[+-]\d+\.\d\d", text)) >= 10  # scores of both signs


def test_alpha_slider_and_run_update_live_metrics(page, dashboard):
    page.get_by_role("button", name="clear features").click()
    page.get_by_role("button", name="add feature").click()
    # The new feature's α slider is the only one at 5 (SAE layer 16, vector α 4, global × 1, replay 0).
    slider = page.locator("[role=slider][aria-valuenow='5']")
    slider.wait_for(timeout=20_000)
    _wait(lambda: "clamp:L25:1187@5" in dashboard.controls.spec.value, 20, "spec with the new feature")
    slider.focus()
    page.keyboard.press("ArrowRight")
    page.keyboard.press("ArrowRight")
    _wait(lambda: dashboard.controls.spec.value == "clamp:L25:1187@6", 60, "α 6 in the spec",
          got=lambda: dashboard.controls.spec.value)
    page.get_by_role("button", name="run", exact=True).click()
    page.get_by_role("tab", name="Observe").click()
    _wait(lambda: _metric_steps(page) > 0, 120, "live metrics")
    dashboard.done_event.wait(180)
    _wait(lambda: _metric_steps(page) >= 10, 30, "metrics after the rollout")
    assert dashboard.last[0].spec == "clamp:L25:1187@6"
    page.screenshot(path=str(ARTIFACTS / "dashboard_after_run.png"))


def test_stop_stops(page, dashboard):
    dashboard.controls.steps.value = 400
    try:
        page.get_by_role("button", name="run", exact=True).click()
        _wait(lambda: dashboard.worker.busy.is_set() and len(dashboard.metrics.t) > 0, 120, "rollout start")
        page.get_by_role("button", name="stop").click()
        _wait(lambda: dashboard.done_event.is_set(), 60, "stop")
        # Server side: click received -> rollout ended. (The click itself can take seconds to leave a
        # SwiftShader-bound page while it draws the moving robot.)
        assert dashboard.stop_latency_s is not None and dashboard.stop_latency_s < 1.0
        assert dashboard.last[0].stopped and len(dashboard.last[0].steps) < 400
        _wait(lambda: "stopped" in page.locator("body").inner_text(), 20, "status 'stopped'")
    finally:
        dashboard.controls.steps.value = 24


def test_two_tabs_share_one_session(browser, page, dashboard):
    """server.gui is shared: an edit in tab 2 changes the one steering state both tabs show."""
    other = browser.new_page(viewport={"width": 1100, "height": 720})
    try:
        other.goto(f"http://127.0.0.1:{dashboard.server.get_port()}")
        other.get_by_role("tab", name="Steer").wait_for(timeout=60_000)
        _wait(lambda: len(dashboard.server.get_clients()) >= 2, 30, "two clients")
        dashboard.controls.add("L27:188")
        _wait(lambda: "L27:188" in dashboard.controls.spec.value, 10, "spec with L27:188")
        other.get_by_role("button", name="clear features").click(timeout=90_000)
        _wait(lambda: dashboard.controls.spec.value == "none", 30, "tab 2's edit in the shared state")
        _wait(lambda: page.get_by_role("button", name="run", exact=True).is_visible(), 30, "tab 1 alive")
    finally:
        other.close()
