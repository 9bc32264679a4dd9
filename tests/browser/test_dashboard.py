"""The dashboard in a real (headless, software-WebGL) browser: load, 3D view, layout during a run, every
spec kind typed, what-if preview, one-click adds, shared URLs, stop, several tabs."""

import re
import time
from pathlib import Path

import numpy as np
import pytest

VIEWPORT = {"width": 1400, "height": 900}  # conftest's page size
# Screenshots go only to the ignored tests/artifacts/: tests never write tracked files. The README's
# screenshot is refreshed on purpose with `make screenshot` (scripts/screenshot.py).
ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts"
WHATIF_TARGET_S = 1.0  # slider release -> paths drawn, on an idle 2-core box (benchmarks/bench_dashboard.py)


def _wait(pred, timeout=60.0, what="", got=None):
    t0 = time.time()
    while not pred():
        assert time.time() - t0 < timeout, f"timed out waiting for {what}" + (f" (got {got()!r})" if got else "")
        time.sleep(0.1)


def _metric_steps(page) -> int:
    el = page.locator("#vlalens-metrics")
    if el.count() == 0:
        return 0
    m = re.search(r"steps (\d+)", el.first.inner_text())
    return int(m.group(1)) if m else 0


def _in_view(page, selector: str) -> bool:
    """The element is laid out, non-empty and entirely inside the viewport (no scrolling needed)."""
    box = page.locator(selector).first.bounding_box()  # a slider's [role=slider] is its ~10 px thumb
    return (box is not None and box["width"] > 3 and box["height"] > 3 and box["x"] >= 0 and box["y"] >= 0
            and box["x"] + box["width"] <= VIEWPORT["width"] + 1 and box["y"] + box["height"] <= VIEWPORT["height"] + 1)


def _apply(page, dashboard, spec: str, timeout: float = 60.0) -> None:
    page.locator("#vlalens-spec").fill(spec)
    _wait(lambda: dashboard.controls.spec.value == spec, 20, f"typed {spec!r}", got=lambda: dashboard.controls.spec.value)
    page.get_by_role("button", name="apply spec").click()
    # The state behind the widgets must give back the same spec (the SAE-vector bug gave "none").
    _wait(lambda: dashboard.controls.current_spec() == spec and dashboard.controls.spec.value == spec, timeout,
          f"applied {spec!r}", got=lambda: dashboard.controls.current_spec())


def _chunk_s(dashboard) -> float:
    """One bare chunk at the current observation, timed in the worker (the what-if needs one, plus one
    the first time at an observation): the load-independent yardstick for the what-if latency."""
    import threading

    box, done = {}, threading.Event()

    def fn(w):
        obs = w.observation()
        t0 = time.perf_counter()
        dashboard.model.predict_chunk(obs)
        return time.perf_counter() - t0

    dashboard.worker.side("timing", fn, lambda r, e: (box.update(r=r, e=e), done.set()))
    assert done.wait(120) and box["e"] is None, box.get("e")
    return box["r"]


def test_page_loads_and_3d_canvas_is_drawn(page, dashboard):
    from PIL import Image

    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    time.sleep(6)  # SwiftShader: a few seconds per frame for the first draws
    shot = ARTIFACTS / "dashboard_loaded.png"
    page.screenshot(path=str(shot))
    img = np.asarray(Image.open(shot).convert("L"), float)
    view = img[:, 360:900]  # the 3D area between the control panel (left) and the Live column
    assert view.std() > 5, "3D view looks uniform (nothing drawn)"


def test_every_spec_kind_typed_and_applied(page, dashboard):
    for spec in ["clamp:L25:1187-@10", "add:L19:1207@-3[steps=0-20]", "random:5/L21-26@5#3",
                 'prompt:"move fast, "', "sae:L16:F345@8", "sae:L16:v=open_close@8", "concept:fast/3@10",
                 "random-vector:L16:~open_close@8#2", "clamp:L25:1187@5;sae:L16:F3@8"]:
        _apply(page, dashboard, spec)
    # The SAE vector case shows its vector in the dropdown and the mode, not an empty field.
    _apply(page, dashboard, "sae:L16:v=open_close@8")
    _wait(lambda: page.evaluate("Array.from(document.querySelectorAll('input')).some(e => e.value === 'open_close')"),
          30, "the vector dropdown showing open_close")
    assert dashboard.controls.vector.value == "open_close" and dashboard.controls.mode.value == "SAE vector"
    # A bad spec names the bad value and leaves the steering as it was.
    page.locator("#vlalens-spec").fill("clamp:L25:x@5")
    page.get_by_role("button", name="apply spec").click()
    _wait(lambda: "neuron" in dashboard.controls.error.content, 20, "error line")
    assert dashboard.controls.current_spec() == "sae:L16:v=open_close@8"


def test_vocabulary_search_and_one_click_add_with_sign(page, dashboard):
    _apply(page, dashboard, "none")
    page.get_by_text("Vocabulary", exact=True).first.click()  # the Analyse rail: one click opens its column
    page.get_by_role("button", name="search neurons").click()
    out = page.locator("#vlalens-vocab")
    out.wait_for(timeout=60_000)
    text = out.inner_text()
    assert "L25:1187 (+)" in text and "L25:1187 (−)" in text
    assert len(re.findall(r"[+-]\d+\.\d\d", text)) >= 10  # scores of both signs
    # Bars fit their panel: nothing is wider than the Analyse column (the old bars overflowed).
    widths = page.evaluate("Array.from(document.querySelectorAll('#vlalens-vocab *')).map(e => e.scrollWidth - e.clientWidth)")
    assert max(widths) <= 1, "vocabulary bars overflow their panel"
    page.get_by_role("button", name="L25:1187-", exact=True).click()
    _wait(lambda: dashboard.controls.current_spec() == "clamp:L25:1187-@5", 30, "one-click add with the − side",
          got=lambda: dashboard.controls.current_spec())


def test_effect_list_ranks_neurons_and_adds_one_with_its_sign(page, dashboard):
    _apply(page, dashboard, "none")
    page.get_by_text("Effect", exact=True).first.click()  # the Analyse rail, Effect tab
    page.get_by_role("button", name="rank neurons at this frame").click()
    page.locator("#vlalens-effect").wait_for(timeout=180_000)
    text = page.locator("#vlalens-effect").inner_text()
    refs = re.findall(r"L\d+:\d+-?", text)
    assert len(refs) >= 5 and "speed" in text
    first = dashboard.effect.picks.options[0]
    assert re.fullmatch(r"L\d+:\d+-?", first)
    page.get_by_role("button", name=first, exact=True).click()
    _wait(lambda: dashboard.controls.current_spec() == f"clamp:{first}@5", 30, "the top neuron added with its sign",
          got=lambda: dashboard.controls.current_spec())


def test_slider_change_draws_whatif_paths(page, dashboard):
    _apply(page, dashboard, "clamp:L25:1187-@5")
    _wait(lambda: dashboard.whatif.last is not None and dashboard.whatif.last[0].spec == "clamp:L25:1187-@5", 120,
          "first preview of the spec")
    _chunk_s(dashboard)  # warm
    chunk = _chunk_s(dashboard)
    n = dashboard.whatif.drawn
    slider = page.locator("#vlalens-alpha-L25-1187-")
    slider.focus()
    t0 = time.perf_counter()
    page.keyboard.press("ArrowRight")  # α 5 -> 5.5: one slider step, as a release after a drag
    _wait(lambda: dashboard.whatif.drawn > n and dashboard.whatif.last[0].spec == "clamp:L25:1187-@5.5", 60,
          "what-if paths for the new α", got=lambda: dashboard.whatif.last[0].spec)
    wall = time.perf_counter() - t0
    res, _ = dashboard.whatif.last
    assert res.steered_path.shape == res.base_path.shape == (dashboard.model.info.chunk_size + 1, 3)
    assert res.divergence() > 0  # the clamp changes the plan
    _wait(lambda: "what-if" in page.locator("#vlalens-whatif").inner_text(), 20, "what-if summary in the page")
    print(f"\nwhat-if: key press -> paths queued {wall:.2f} s; server {dashboard.whatif.last_latency_s:.2f} s; "
          f"one bare chunk {chunk:.2f} s")
    # Load-independent form of the 1 s target: the preview costs one chunk (the unsteered one is reused)
    # plus overhead. The absolute latency on an idle box is the benchmark's job.
    assert dashboard.whatif.last_latency_s < max(WHATIF_TARGET_S, 2.5 * chunk + 0.3)


def test_whatif_draws_the_matched_random_controls(page, dashboard):
    """"random controls" = 2: the spec's matched random controls as black paths beside the steered one,
    their distances in the summary; back to 0, they are gone."""
    _apply(page, dashboard, "clamp:L25:1187-@5")
    box = page.locator("#vlalens-whatif-controls")
    box.fill("2")
    box.press("Enter")
    _wait(lambda: dashboard.whatif.last is not None and len(dashboard.whatif.last[0].control_paths) == 2, 120,
          "two control paths", got=lambda: dashboard.whatif.last and dashboard.whatif.last[0].control_specs)
    res, _ = dashboard.whatif.last
    assert res.spec == "clamp:L25:1187-@5" and res.control_specs == ["random:L25-@5#0", "random:L25-@5#1"]
    _wait(lambda: "matched random" in page.locator("#vlalens-whatif").inner_text(), 20, "controls in the summary")
    box.fill("0")
    box.press("Enter")
    _wait(lambda: not dashboard.whatif.last[0].control_paths, 120, "no control paths at 0")


def test_run_shows_sliders_metrics_and_coactivation_together(page, dashboard):
    from PIL import Image

    _apply(page, dashboard, "sae:L16:v=open_close@8")
    dashboard.controls.steps.value = 200  # long enough to still run after the checks; stopped below
    try:
        page.get_by_role("button", name="run", exact=True).click()
        _wait(lambda: dashboard.worker.busy.is_set() and len(dashboard.metrics.t) >= 9, 180, "rollout past its first chunk")
        _wait(lambda: "intended" in page.locator("#vlalens-coact").inner_text(), 120, "co-activation bars")
        # All three at once, without scrolling or switching tabs, beside the 3D view.
        for sel in ("#vlalens-vector-alpha", "#vlalens-multiplier", "#vlalens-metrics", "#vlalens-coact", "#vlalens-whatif"):
            _wait(lambda: _in_view(page, sel), 30, f"{sel} in view during the run",
                  got=lambda: page.locator(sel).first.bounding_box())
        coact = page.locator("#vlalens-coact").inner_text()
        assert "✓" in coact  # the vector's own features are the intended ones (seed A Fig. 4)
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        toast = page.locator(".mantine-Notification-root button")  # "software WebGL detected": not ours to show
        if toast.count():
            toast.first.click()
        page.screenshot(path=str(ARTIFACTS / "dashboard_mid_rollout.png"))
        assert dashboard.worker.busy.is_set(), "the rollout ended before the checks: they must run during it"
        dashboard.stop()
        assert dashboard.done_event.wait(60)
    finally:
        dashboard.controls.steps.value = 24
    _wait(lambda: _metric_steps(page) >= 10, 30, "metrics after the rollout")
    assert dashboard.last[0].spec == "sae:L16:v=open_close@8"
    # The x axis counts control steps, not clock times.
    axis = page.locator(".uplot .u-axis").first.inner_text()
    assert not re.search(r"\d+/\d+/\d+|am|pm", axis), axis
    img = np.asarray(Image.open(ARTIFACTS / "dashboard_mid_rollout.png").convert("L"), float)
    assert img[:, 360:900].std() > 5


def test_shared_url_restores_the_spec(open_page, page, dashboard):
    _apply(page, dashboard, "clamp:L27:188-@7")
    href = lambda: page.evaluate("location.href")  # noqa: E731  (page.url lags history.replaceState)
    _wait(lambda: "spec=clamp%3AL27%3A188-%407" in href(), 30, "the spec in the address bar", got=href)
    url = href()
    _apply(page, dashboard, "none")
    other = open_page(url.split("/", 3)[3])
    try:
        _wait(lambda: dashboard.controls.current_spec() == "clamp:L27:188-@7", 90, "spec from the link",
              got=lambda: dashboard.controls.current_spec())
    finally:
        other.close()


def test_stop_stops(page, dashboard):
    dashboard.controls.steps.value = 400
    try:
        page.get_by_role("button", name="run", exact=True).click()
        _wait(lambda: dashboard.worker.busy.is_set() and len(dashboard.metrics.t) > 0, 120, "rollout start")
        page.get_by_role("button", name="stop").click()
        _wait(lambda: dashboard.done_event.is_set(), 60, "stop")
        # Server side: click received -> rollout ended. (The click itself can take seconds to leave a
        # SwiftShader-bound page while it draws the moving robot.)
        ro = dashboard.last[0]
        assert ro.stopped and len(ro.steps) < 400
        # Within 1 s on an idle box; on a loaded one a stop still lands within one step plus at most one
        # chunk (the worker's promise): bound by the rollout's own time per chunk cycle.
        cycle = ro.timing["total_s"] / len(ro.steps) * dashboard.model.info.n_action_steps
        print(f"\nstop latency {dashboard.stop_latency_s:.2f} s (chunk cycle {cycle:.2f} s)")
        assert dashboard.stop_latency_s is not None and dashboard.stop_latency_s < max(1.0, cycle)
        _wait(lambda: "stopped" in page.locator("body").inner_text(), 20, "status 'stopped'")
    finally:
        dashboard.controls.steps.value = 24


@pytest.mark.slow
def test_five_tabs_one_closed_mid_rollout(open_page, page, dashboard):
    """server.gui is shared: five tabs see one session; closing one mid-rollout does not disturb the run."""
    _apply(page, dashboard, "clamp:L25:1187-@5")
    # Small tabs: each software-WebGL tab costs CPU, and four more share the 2 cores with the rollout.
    others = [open_page(viewport={"width": 800, "height": 600}, timeout_s=240) for _ in range(4)]
    try:
        _wait(lambda: len(dashboard.server.get_clients()) >= 5, 60, "five clients")
        others[0].get_by_role("button", name="clear features").click()
        _wait(lambda: dashboard.controls.current_spec() == "none", 30, "tab 2's edit in the shared state")
        dashboard.controls.steps.value = 48
        dashboard.run()
        _wait(lambda: len(dashboard.metrics.t) >= 10, 180, "rollout under way")
        others.pop(1).close()
        assert dashboard.done_event.wait(300), "rollout did not finish"
        ro = dashboard.last[0]
        assert not ro.stopped and (len(ro.steps) == 48 or ro.metrics["success"])
        _wait(lambda: len(dashboard.server.get_clients()) == 4, 30, "the closed tab gone")
        _wait(lambda: _metric_steps(others[-1]) >= 10, 60, "a remaining tab shows the finished run")
    finally:
        dashboard.controls.steps.value = 24
        for o in others:
            o.close()
