"""The dashboard in a real (headless, software-WebGL) browser: load, 3D view, layout during a run, every
spec kind typed, what-if preview, shared URLs, stop, several tabs (the Analyse rail: test_analyse.py)."""

import re
import time

import numpy as np
import pytest
from browser_helpers import (ARTIFACTS, _apply, _body, _chunk_s, _box, _in_view, _metric_steps, _text, _type_spec,
                             _url_spec, _wait)

from core.sim.libero import MAX_STEPS

WHATIF_TARGET_S = 1.0  # slider release -> paths drawn, on an idle 2-core box (benchmarks/bench_dashboard.py)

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
                 "random-vector:L16:~open_close@8#2", "dir:L2:v=fast_slow@-5[pos=text]",
                 "random-dir:L2:~fast_slow@-5#3[pos=text]", "clamp:L25:1187@5;sae:L16:F3@8"]:
        _apply(page, dashboard, spec)
    # The SAE vector case shows its vector in the dropdown and the mode, not an empty field.
    _apply(page, dashboard, "sae:L16:v=open_close@8")
    shown = "Array.from(document.querySelectorAll('input')).some(e => e.value === %r)"
    _wait(lambda: page.evaluate(shown % "open_close") and page.evaluate(shown % "SAE vector"), 30,
          "the vector dropdown showing open_close and the mode SAE vector")


def test_bad_spec_refused_at_the_spec_box(page, dashboard):
    """A spec the CLI would refuse, of any kind, is refused under the spec box with the bad value and the
    valid range; the steering, its α sliders, the URL and the what-if stay as they were."""
    info = dashboard.model.info
    _apply(page, dashboard, "clamp:L25:1187-@5")
    sliders = page.locator("[role=slider]").count()
    layers = f"0..{info.n_vlm_layers - 1}"
    for bad, words in [("clamp:L99:1@5", ["clamp:L99:1@5", "layer 99", layers]),
                       ("clamp:L25:99999@5", ["neuron 99999", f"0..{info.d_mlp - 1}"]),
                       ("random:5/L21-99@5#3", ["layer 99", layers]),
                       ("concept:zzzz/3@10", ["'zzzz'", "fast"]),
                       ("sae:L16:F99999@8", ["[99999]", "0..4095"]),
                       ("sae:L16:v=nope@4", ["'nope'", "open_close"]),
                       ("clamp:L25:x@5", ["'L25:x'", "L<layer>:<index>"]),
                       ("warp:L3@1", ["'warp'", "expected one of"])]:
        _type_spec(page, dashboard, bad)
        _wait(lambda: all(w in _text(page, "#vlalens-spec-error") for w in words), 30, f"{bad!r} refused",
              got=lambda: _text(page, "#vlalens-spec-error"))
        err = _text(page, "#vlalens-spec-error")
        assert "not applied" in err and "stays 'clamp:L25:1187-@5'" in err and "Traceback" not in err, err
        assert _url_spec(page) == "clamp:L25:1187-@5"
        body = _body(page)
        assert "α L99" not in body and "α L25:99999" not in body and "what-if failed" not in body
        assert page.locator("[role=slider]").count() == sliders
    # At the spec box: the line sits right under it, not in another column.
    box, line = (page.locator(s).first.bounding_box() for s in ("#vlalens-spec", "#vlalens-spec-error"))
    assert abs(line["x"] - box["x"]) < 150 and 0 < line["y"] - box["y"] < 120, (box, line)
    # The same refusal for a feature typed in the feature box.
    page.locator("#vlalens-feature").fill("L99:3")
    _wait(lambda: dashboard.controls.feature.value == "L99:3", 20, "typed feature")
    page.get_by_role("button", name="add feature").click()
    _wait(lambda: "layer 99" in _text(page, "#vlalens-spec-error"), 30, "feature refused",
          got=lambda: _text(page, "#vlalens-spec-error"))
    assert _url_spec(page) == "clamp:L25:1187-@5" and page.locator("[role=slider]").count() == sliders
    page.locator("#vlalens-feature").fill("L25:1187-")  # the shared session's box as it was


def _whatif_for(page, spec: str) -> str:
    """The what-if summary once it is the preview of `spec` (the placeholder names no spec and no distance)."""
    text = _text(page, "#vlalens-whatif")
    return text if spec in text.split() and "cm apart" in text else ""


def _path_pixels(page, name: str = "dashboard_whatif.png") -> dict[str, int]:
    """Pixels of the what-if colours in the 3D view (between the two docked columns, below viser's toast)."""
    from PIL import Image

    from app.panels.whatif import OPEN, CLOSE, STEERED

    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / name))
    img = np.asarray(Image.open(ARTIFACTS / name).convert("RGB"), int)[160:, 340:950]
    near = lambda c: int((np.abs(img - np.asarray(c)).max(-1) < 40).sum())  # noqa: E731
    return dict(steered=near(STEERED), gripper=near(OPEN) + near(CLOSE))


def test_slider_change_draws_whatif_paths(page, dashboard):
    dashboard.reset()  # from the init state, whatever ran before
    _apply(page, dashboard, "clamp:L25:1187-@5")
    _wait(lambda: _whatif_for(page, "clamp:L25:1187-@5"), 120, "first preview of the spec in the page",
          got=lambda: _text(page, "#vlalens-whatif"))
    _chunk_s(dashboard)  # warm
    chunk = _chunk_s(dashboard)
    slider = page.locator("#vlalens-alpha-L25-1187-")
    slider.focus()
    t0 = time.perf_counter()
    page.keyboard.press("ArrowRight")  # α 5 -> 5.5: one slider step, as a release after a drag
    _wait(lambda: _whatif_for(page, "clamp:L25:1187-@5.5"), 60, "the what-if summary of the new α in the page",
          got=lambda: _text(page, "#vlalens-whatif"))
    wall = time.perf_counter() - t0
    text = _whatif_for(page, "clamp:L25:1187-@5.5")
    cm = re.search(r"end points ([\d.]+) cm apart", text).group(1)
    res, _ = dashboard.whatif.last
    assert res.steered_path.shape == res.base_path.shape == (dashboard.model.info.chunk_size + 1, 3)
    assert cm == f"{res.divergence() * 100:.1f}" and res.divergence() > 0  # the clamp changes the plan
    # The paths are drawn in the 3D view: the steered orange and the gripper-coloured points on screen.
    toast = page.locator(".mantine-Notification-root button")  # "software WebGL detected" covers the top
    if toast.count():
        toast.first.click()
    time.sleep(2)  # SwiftShader: a frame or two
    px = _path_pixels(page)
    dashboard.whatif.clear()  # the same view without the paths: what the paths themselves add
    time.sleep(2)
    bare = _path_pixels(page, "dashboard_whatif_cleared.png")
    assert px["steered"] - bare["steered"] > 50 and px["gripper"] - bare["gripper"] > 50, (px, bare)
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
    _wait(lambda: "matched random (2)" in _whatif_for(page, "clamp:L25:1187-@5"), 120, "two controls in the summary",
          got=lambda: _text(page, "#vlalens-whatif"))
    text = _whatif_for(page, "clamp:L25:1187-@5")
    res, _ = dashboard.whatif.last
    assert res.spec == "clamp:L25:1187-@5" and res.control_specs == ["random:L25-@5#0", "random:L25-@5#1"]
    shown = re.search(r"matched random \(2\): end points ([\d.]+), ([\d.]+) cm from unsteered", text).groups()
    assert list(shown) == [f"{d * 100:.1f}" for d in res.control_divergences()], text
    box.fill("0")
    box.press("Enter")
    _wait(lambda: (t := _whatif_for(page, "clamp:L25:1187-@5")) and "matched random" not in t, 120,
          "no controls in the summary at 0", got=lambda: _text(page, "#vlalens-whatif"))


_BARS_JS = """Array.from(document.querySelectorAll('#vlalens-coact div[style*="grid"]')).map(r => {
  const s = r.children; return [s[0].innerText, parseFloat(s[1].firstElementChild.style.width), s[2].innerText]; })"""


def _coact_bars(page) -> list[tuple[str, float, float]]:
    """(label, drawn bar width %, printed value) of every co-activation bar in the page."""
    return [(label, width, float(v.replace("−", "-"))) for label, width, v in page.evaluate(_BARS_JS)]


def test_run_shows_sliders_metrics_and_coactivation_together(page, dashboard):
    from PIL import Image

    from core.sae.coactivation import intended_features
    from core.steering.spec import parse_spec

    spec = "sae:L16:v=open_close@8"
    _apply(page, dashboard, spec)
    # Runs on after a success (which comes at a step that differs between CPUs) until stopped below.
    dashboard.controls.steps.value, dashboard.controls.stop_at_success.value = MAX_STEPS, False
    try:
        page.get_by_role("button", name="run", exact=True).click()
        # A sync point only (the page still shows the last rollout's step count until this one's first flush).
        _wait(lambda: dashboard.worker.busy.is_set() and len(dashboard.metrics.t) >= 9, 180, "rollout past its first chunk")
        assert "running rollout" in _body(page)
        _wait(lambda: "intended" in _text(page, "#vlalens-coact"), 120, "co-activation bars")
        # All three at once, without scrolling or switching tabs, beside the 3D view.
        for sel in ("#vlalens-vector-alpha", "#vlalens-multiplier", "#vlalens-metrics", "#vlalens-coact", "#vlalens-whatif"):
            _wait(lambda: _in_view(page, sel), 30, f"{sel} in view during the run", got=lambda: _box(page, sel))
        # The bars as drawn: ✓ on exactly the features the vector writes (core's rule, as `vlalens sae coact`;
        # seed A Fig. 4), every printed value nonzero, and each bar as long as its value (the longest of
        # its list at 100 %).
        bars = _coact_bars(page)
        own = set(intended_features(parse_spec(spec)))
        marked = {int(re.search(r"F(\d+)", b[0]).group(1)): "✓" in b[0] for b in bars}
        assert any(marked.values()) and all(m == (f in own) for f, m in marked.items()), (bars, sorted(own)[:20])
        for group in ([b for b in bars if "✓" in b[0]], [b for b in bars if "✓" not in b[0]]):
            top = max((abs(v) for _, _, v in group), default=1.0)  # a vector's own features can fill the top 10
            for label, width, v in group:
                assert v != 0 and abs(width - 100 * abs(v) / top) <= 1 + 100 * 0.006 / top, (label, width, v, top)
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        toast = page.locator(".mantine-Notification-root button")  # "software WebGL detected": not ours to show
        if toast.count():
            toast.first.click()
        page.screenshot(path=str(ARTIFACTS / "dashboard_mid_rollout.png"))
        assert dashboard.worker.busy.is_set(), "the rollout ended before the checks: they must run during it"
        dashboard.stop()  # the stop button's own click is test_stop_stops'
        assert dashboard.done_event.wait(60)
    finally:
        if dashboard.worker.running():  # a failed check must not leave the shared session running
            dashboard.stop()
            dashboard.done_event.wait(60)
        dashboard.controls.steps.value, dashboard.controls.stop_at_success.value = 24, True
    _wait(lambda: _metric_steps(page) >= 10 and "rollout stopped: " in _body(page), 30, "metrics and status after the rollout")
    assert f"spec {spec}" in _body(page)
    # The x axis counts control steps, not clock times.
    axis = page.locator(".uplot .u-axis").first.inner_text()
    assert not re.search(r"\d+/\d+/\d+|am|pm", axis), axis
    img = np.asarray(Image.open(ARTIFACTS / "dashboard_mid_rollout.png").convert("L"), float)
    assert img[:, 360:900].std() > 5
    # A neuron clamp next: the SAE run's bars are not left on screen as if they were its own.
    _apply(page, dashboard, "clamp:L25:1187-@5")
    _wait(lambda: "no SAE steer" in _text(page, "#vlalens-coact"), 30, "co-activation cleared",
          got=lambda: _text(page, "#vlalens-coact"))
    assert not _coact_bars(page) and "✓" not in _text(page, "#vlalens-coact")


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
    # Unticked as a user does (Task folder): the rollout then runs on past a success, until the stop below.
    page.get_by_text("Task", exact=True).first.click()
    page.locator("#vlalens-stop-at-success").uncheck()
    _wait(lambda: dashboard.controls.stop_at_success.value is False, 20, "'stop at success' unticked",
          got=lambda: dashboard.controls.stop_at_success.value)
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
        _wait(lambda: "rollout stopped: " in _body(page), 20, "status 'stopped'")
        # Stop again once nothing runs: the status keeps saying what is true, never "stopping…".
        page.get_by_role("button", name="stop").click()
        _wait(lambda: "stop: nothing is running" in _body(page), 20, "the second stop answered",
              got=lambda: _body(page)[:300])
        time.sleep(2)
        body = _body(page)
        assert "stopping" not in body and "rollout stopped: " in body, body[:300]
    finally:
        if dashboard.worker.running():
            dashboard.stop()
            dashboard.done_event.wait(60)
        dashboard.controls.steps.value, dashboard.controls.stop_at_success.value = 24, True
        page.get_by_text("Task", exact=True).first.click()  # folded again, as the other tests find it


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
