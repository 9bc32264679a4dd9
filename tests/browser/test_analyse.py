"""The dashboard's Analyse rail in a real (headless, software-WebGL) browser: vocabulary search and the Effect
tab's analyses at the current frame, each one click from the steering; and the Direction tab's target-speed
slider driving a live rollout."""

import re
import time

from browser_helpers import ARTIFACTS, _apply, _text, _url_spec, _wait

from core.sim.libero import MAX_STEPS


def _layers(text: str) -> set[int]:
    """The layers a panel names as L<n>, whole words only ("L1" is not read out of "L10")."""
    return {int(n) for n in re.findall(r"\bL(\d+)\b", text)}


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
    # The header shows the instructions the contrast ran on, not its template.
    task = dashboard.worker.sim.instruction
    assert "{t}" not in text and f"“quickly {task}”" in text and f"“slowly {task}”" in text, text[:300]
    first = refs[0]  # the top bar's neuron, with its sign, is one click away
    page.get_by_role("button", name=first, exact=True).click()
    _wait(lambda: dashboard.controls.current_spec() == f"clamp:{first}@5", 30, "the top neuron added with its sign",
          got=lambda: dashboard.controls.current_spec())


def test_token_split_at_this_frame(page, dashboard):
    _apply(page, dashboard, "none")
    page.get_by_text("Effect", exact=True).first.click()
    page.get_by_role("button", name="split by token type at this frame").click()
    page.locator("#vlalens-tokens").wait_for(timeout=180_000)
    text = page.locator("#vlalens-tokens").inner_text()
    # The embedded policy's manner word runs through the text tokens (docs/results/inputs.md).
    assert re.search(r"speed: [\d.]+ % through text tokens, 90 % of it in layers 0–\d+", text), text[:300]
    assert set(dashboard.model.info.steerable_vlm_layers[:8]) <= _layers(text), text[:300]
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "dashboard_tokens.png"))


def test_direction_scan_at_this_frame_adds_the_best_layer(page, dashboard):
    _apply(page, dashboard, "none")
    page.get_by_text("Effect", exact=True).first.click()
    t0 = time.perf_counter()
    page.get_by_role("button", name="scan directions at this frame").click()
    page.locator("#vlalens-scan").wait_for(timeout=300_000)
    wall = time.perf_counter() - t0
    text = page.locator("#vlalens-scan").inner_text()
    best = int(re.search(r"best L(\d+)", text).group(1))
    assert "fast_slow" in text and set(range(13)) <= _layers(text), text[:400]
    print(f"\ndirection scan at one frame: {wall:.1f} s click -> bars")
    page.get_by_role("button", name="add the best layer's direction").click()
    want = f"dir:L{best}:v=fast_slow@5[pos=text]"
    _wait(lambda: _url_spec(page) == want, 30, "the best layer's direction added", got=lambda: _url_spec(page))


def _target_line(page) -> tuple[float, float] | None:
    """(target ratio, α) from the live metrics' controller line, None before the controller's first chunk."""
    m = re.search(r"target ([\d.]+)× = [\d.]+ mm/step · α ([+-][\d.]+)", _text(page, "#vlalens-target"))
    return (float(m.group(1)), float(m.group(2))) if m else None


def test_target_speed_slider_re_aims_the_live_controller(page, dashboard):
    """The Direction tab's target-speed slider, moved mid-rollout: the steering's target: steer re-aims (URL and
    spec box), and the controller, shown under the live metrics, keeps its α and turns it toward the new goal."""
    spec = "target:1.5(dir:L2:v=fast_slow@0[pos=text])[ref=5.2]"  # 7.8 mm/step: faster than the arm goes
    _apply(page, dashboard, spec)
    # Runs on after a success (which comes at a step that differs between CPUs) until stopped below.
    dashboard.controls.steps.value, dashboard.controls.stop_at_success.value = MAX_STEPS, False
    try:
        page.get_by_role("button", name="run", exact=True).click()
        _wait(lambda: (_target_line(page) or (0, 0))[1] >= 10, 240, "the controller raising α toward 1.5x",
              got=lambda: _text(page, "#vlalens-target"))
        page.get_by_text("Direction", exact=True).first.click()
        slider = page.locator("#vlalens-target-speed")
        slider.wait_for(timeout=30_000)
        slider.focus()
        for _ in range(6):  # 0 -> 0.3 in slider steps of 0.05: 1.56 mm/step, slower than the arm goes
            page.keyboard.press("ArrowRight")
        new = spec.replace("target:1.5", "target:0.3")
        _wait(lambda: _url_spec(page) == new, 60, "the steering re-aimed", got=lambda: _url_spec(page))
        _wait(lambda: (_target_line(page) or (0, 0))[0] == 0.3, 60, "the new target under the live metrics",
              got=lambda: _text(page, "#vlalens-target"))
        # The line already shows a chunk of the new error (α + gain·err, err ∈ [−1, 0)): a carried α of 10 may
        # read 0 here. A restarted controller's history starts at α 0 and only falls; a carried one holds α ≥ 10.
        live = dashboard.metrics.controller
        assert live is not None and live.ratio == 0.3
        reached = max(c["alpha"] for c in live.state.chunks)
        assert reached >= 10, f"the controller restarted at its start α instead of keeping the one it reached ({live.state.chunks})"
        _wait(lambda: (_target_line(page) or (0, reached))[1] < reached, 120, "α turning toward the slower target",
              got=lambda: _text(page, "#vlalens-target"))
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "dashboard_target.png"))
        assert dashboard.worker.busy.is_set(), "the rollout ended before the checks: they must run during it"
    finally:
        if dashboard.worker.running():
            dashboard.stop()
            dashboard.done_event.wait(60)
        dashboard.controls.steps.value, dashboard.controls.stop_at_success.value = 24, True
