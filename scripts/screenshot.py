"""Refresh the README's dashboard screenshot (assets/screenshots/dashboard.png) on purpose: `make screenshot`.

Starts the dashboard in-process on the embedded model, opens it in Debian's headless Chromium, types a
steer into the spec box (default: the SAE open_close vector at α = 16), runs it and screenshots the page
mid-rollout. Tests never write this tracked file; they keep their screenshots in tests/artifacts/.
    .venv/bin/python scripts/screenshot.py [--out assets/screenshots/dashboard.png] [--steps 100]

Other views, for a look before calling a panel done: `--model DIR`, `--probes DIR` (Analyse → Knows loads a
`probe fit` dir and is shown), `--meter PATH` (the rollout draws its failure risk), `--at F` (the shot at
fraction F of the rollout; 1: after it ended).
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.headless import CHROMIUM, CHROMIUM_ARGS, free_port  # noqa: E402
from core.paths import ASSETS, cache_dir  # noqa: E402



def _steps_shown(page) -> int:
    el = page.locator("#vlalens-metrics")
    m = re.search(r"steps (\d+)", el.first.inner_text()) if el.count() else None
    return int(m.group(1)) if m else 0


def _wait(pred, timeout: float, what: str) -> None:
    t0 = time.time()
    while not pred():
        if time.time() - t0 > timeout:
            raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(0.25)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=str(ASSETS / "screenshots" / "dashboard.png"))
    ap.add_argument("--steps", type=int, default=100, help="rollout length; the shot is taken at about half")
    ap.add_argument("--face-budget", type=int, default=8000)
    ap.add_argument("--spec", default="sae:L16:v=open_close@16", help="the steer shown (typed into the spec box)")
    ap.add_argument("--model", default=None, help="hub id or checkpoint dir (default: the embedded SmolVLA-135)")
    ap.add_argument("--probes", default=None, help="a `vlalens probe fit` dir: shown in Analyse → Knows")
    ap.add_argument("--meter", default=None, help="a saved failure meter (`probe failure --save PATH`)")
    ap.add_argument("--at", type=float, default=0.5, help="the shot at this fraction of the rollout (1: at its end)")
    args = ap.parse_args()

    import torch
    from playwright.sync_api import sync_playwright

    from app.server import Dashboard
    from core.models import load_model

    torch.set_num_threads(1)
    model = load_model(args.model, device="cpu")
    app = Dashboard(model, port=free_port(), steps=args.steps, face_budget=args.face_budget,
                    export_dir=cache_dir("screenshot-export"))
    try:
        _wait(lambda: "ready" in app.controls.status.content, 300, "the dashboard to be ready")
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.set_default_timeout(90_000)
            page.goto(f"http://127.0.0.1:{app.server.get_port()}")
            page.get_by_role("button", name="run", exact=True).wait_for()
            page.locator("canvas").first.wait_for()
            time.sleep(6)  # SwiftShader: the first frames take seconds
            # viser's "Software WebGL rendering detected" notice would cover the scene in the shot.
            page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")
            if args.probes:
                app.knows.source.value = args.probes
                app.knows.load_results(args.probes)
                page.get_by_role("tab", name="Knows").click()
            if args.meter:
                app.knows.meter_path.value = args.meter
            page.locator("#vlalens-spec").fill(args.spec)
            _wait(lambda: app.controls.spec.value == args.spec, 30, f"the typed spec {args.spec!r}")
            page.get_by_role("button", name="apply spec").click()
            # The dashboard holds one steer per neuron or feature: a cluster spec applies in that canonical form.
            from app.state import state_from_spec

            applied = state_from_spec(args.spec).spec()
            _wait(lambda: app.controls.current_spec() == applied, 60, f"the applied spec {applied!r}")
            page.get_by_role("button", name="run", exact=True).click()
            if args.at >= 1:
                app.done_event.wait(900)
                time.sleep(3)  # the last chart update reaches the browser
            else:
                _wait(lambda: _steps_shown(page) >= int(args.steps * args.at), 900, "the rollout's shot point")
            out = Path(args.out)
            out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(out))
            app.done_event.wait(300)
            browser.close()
        print(f"wrote {out} (spec {args.spec}, shot at {args.at:g} of {args.steps} steps)")
    finally:
        app.close()


if __name__ == "__main__":
    main()
