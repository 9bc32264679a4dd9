"""Live-rollout rate: control steps/s of a rollout driven by the dashboard (UI + a connected headless
Chromium) vs the headless runner (`run_rollout`), same model, task, seed and steps, in one run.
Target: >= 10 steps/s and <= 10 % slower than headless."""

from __future__ import annotations

import socket
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
STEPS = 64

import torch  # noqa: E402

torch.set_num_threads(1)  # a 2-thread chunk is 8-20x slower on a shared 2-core box (README: Threads)


def headless(model) -> float:
    from core.experiments.rollout import run_rollout

    out = {}

    def job():  # its own thread, like the dashboard's worker (GL context affinity)
        ro = run_rollout(model, {"suite": "libero_object", "task": 0, "init": 0}, (), steps=STEPS, seed=0)
        out["rate"] = ro.timing["steps"] / ro.timing["total_s"]

    t = threading.Thread(target=job)
    t.start()
    t.join()
    return out["rate"]


def dashboard(model) -> float:
    from playwright.sync_api import sync_playwright

    from app.server import Dashboard

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    app = Dashboard(model, port=port, steps=STEPS, face_budget=8000)
    while "ready" not in app.controls.status.content:
        time.sleep(0.5)
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path="/usr/bin/chromium", args=[
            "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--enable-unsafe-swiftshader"])
        page = b.new_page()
        page.goto(f"http://127.0.0.1:{port}")
        page.locator("canvas").first.wait_for(timeout=90_000)
        app.run()
        app.done_event.wait(600)
        b.close()
    ro = app.last[0]
    app.close()
    return ro.timing["steps"] / ro.timing["total_s"]


def main() -> int:
    from core.models import load_model

    model = load_model()
    h = headless(model)
    d = dashboard(model)
    print(f"headless {h:.2f} steps/s | dashboard+browser {d:.2f} steps/s | ratio {d / h:.3f} "
          f"(target >= 10 steps/s, ratio >= 0.90)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
