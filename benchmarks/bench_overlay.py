"""The live rollout's rate with the saliency overlay off and on (each map kind), in one run, and the cost
of one map: the overlay keeps to a budget (app/panels/camera.py: ≤ 25 % of the rollout's time), so the
rate with it on should be ≥ 0.75 × off whatever the map costs (each kind's second rollout: the first
map of a kind is drawn at once, to learn its cost). With --screenshot PATH a headless
Chromium also shoots the dashboard mid-rollout with the overlay on.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_overlay.py [--steps 64] [--screenshot /tmp/overlay.png]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from app.headless import CHROMIUM, CHROMIUM_ARGS, free_port  # noqa: E402

torch.set_num_threads(1)
SPEC = "clamp:L25:1187-@5"


def rate(app, overlay: bool, method: str = "attention") -> tuple[float, int]:
    app.camera.overlay.value, app.camera.method.value = overlay, method
    maps = app.camera.maps
    app.done_event.clear()
    app.run()
    assert app.done_event.wait(900), "rollout did not finish"
    ro = app.last[0]
    return ro.timing["steps"] / ro.timing["total_s"], app.camera.maps - maps


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=64)
    ap.add_argument("--screenshot", default=None)
    args = ap.parse_args()
    from app.server import Dashboard
    from core.models import load_model

    model = load_model()
    port = free_port()
    app = Dashboard(model, port=port, steps=args.steps, face_budget=8000, whatif=False,
                    export_dir="/tmp/vlalens-bench-overlay")
    while "ready" not in app.controls.status.content:
        time.sleep(0.5)
    app.controls.load_spec(SPEC)
    rows = [("off", *rate(app, False))]
    for method in ("attention", "occlusion", "gradient"):
        rate(app, True, method)  # the first map of a kind is drawn at once, to learn its cost
        rows.append((method, *rate(app, True, method)))
        rows.append(("off", *rate(app, False)))
    if args.screenshot:
        from playwright.sync_api import sync_playwright

        with sync_playwright() as p:
            b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = b.new_page(viewport={"width": 1400, "height": 900})
            page.goto(f"http://127.0.0.1:{port}")
            page.locator("canvas").first.wait_for(timeout=120_000)
            app.camera.overlay.value, app.camera.method.value = True, "attention"
            app.controls.steps.value = 300  # long enough to be mid-rollout after two maps
            app.done_event.clear()
            drawn = app.camera.maps
            app.run()
            t0 = time.time()
            while app.camera.maps < drawn + 2 and time.time() - t0 < 300 and not app.done_event.is_set():
                time.sleep(0.5)
            time.sleep(3)  # the image and caption reach the page
            page.screenshot(path=args.screenshot)
            app.done_event.wait(900)
            b.close()
    app.close()
    off = [r for m, r, _ in rows if m == "off"]
    base = sum(off) / len(off)
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; {args.steps} steps, spec {SPEC}")
    for m, r, n in rows:
        print(f"  overlay {m:10s} {r:6.2f} steps/s  ({n} maps)  ÷ mean off {r / base:.2f}")
    print("target: every overlay ÷ off >= 0.75 (the overlay's budget is 25 % of the rollout's time)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
