"""Helpers of the browser tests: waiting on the page, reading it, and typing a spec as a user does."""

import re
import time
from pathlib import Path

VIEWPORT = {"width": 1400, "height": 900}  # conftest's page size
# Screenshots go only to the ignored tests/artifacts/: tests never write tracked files. The README's
# screenshot is refreshed on purpose with `make screenshot` (scripts/screenshot.py).
ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts"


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


_BOX_JS = """s => { const e = document.querySelector(s);
  if (!e || getComputedStyle(e).visibility !== 'visible') return null;
  const r = e.getBoundingClientRect(); return {x: r.x, y: r.y, width: r.width, height: r.height}; }"""


def _box(page, selector: str) -> dict | None:
    """The element's box in the page, read in one evaluation: a panel whose HTML is replaced at every
    update (the live metrics) detaches between a locator's lookup and its bounding_box(), which then says
    None for as long as the updates come faster than the round trip."""
    return page.evaluate(_BOX_JS, selector)


def _in_view(page, selector: str) -> bool:
    """The element is laid out, non-empty and entirely inside the viewport (no scrolling needed)."""
    box = _box(page, selector)  # a slider's [role=slider] is its ~10 px thumb
    return (box is not None and box["width"] > 3 and box["height"] > 3 and box["x"] >= 0 and box["y"] >= 0
            and box["x"] + box["width"] <= VIEWPORT["width"] + 1 and box["y"] + box["height"] <= VIEWPORT["height"] + 1)


def _text(page, selector: str) -> str:
    el = page.locator(selector)
    return el.first.inner_text() if el.count() else ""


def _url_spec(page) -> str:
    """The spec in the address bar: the page writes the steering state's spec there after every change."""
    return page.evaluate("new URL(location.href).searchParams.get('spec') || 'none'")


def _type_spec(page, dashboard, spec: str) -> None:
    page.locator("#vlalens-spec").fill(spec)
    # The typed text reaches the server before the click reads it (nothing in the page shows that).
    _wait(lambda: dashboard.controls.spec.value == spec, 20, f"typed {spec!r}", got=lambda: dashboard.controls.spec.value)
    page.get_by_role("button", name="apply spec").click()


_APPLIED_JS = """[new URL(location.href).searchParams.get('spec') || 'none',
  (document.getElementById('vlalens-spec') || {}).value,
  ((document.getElementById('vlalens-spec-error') || {}).innerText || '').trim()]"""


def _apply(page, dashboard, spec: str, timeout: float = 60.0) -> None:
    _type_spec(page, dashboard, spec)
    # Read from the page (one round trip per poll: SwiftShader keeps its main thread busy): the address
    # bar carries the spec the state behind the widgets gives back (the SAE-vector bug gave "none"), the
    # box shows it, and nothing was refused.
    _wait(lambda: page.evaluate(_APPLIED_JS) == [spec, spec, ""], timeout, f"applied {spec!r}",
          got=lambda: page.evaluate(_APPLIED_JS))


def _body(page) -> str:
    return page.locator("body").inner_text()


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
