"""Live-rollout rate and what-if latency of the dashboard, with and without a connected headless Chromium,
against the headless runner (`run_rollout`): same model, task, seed and steps, all in one run, so the
ratios hold on a loaded box even when the absolute numbers do not.

Conditions (each `--rounds` times, interleaved): headless runner, sync and async | dashboard, no browser |
dashboard + Chromium, sync and async | dashboard + Chromium with every step pushed to the scene (no throttle,
the old behaviour).
For the two browser conditions, the cores each process used meanwhile (the dashboard's, and Chromium's
by kind: gpu-process is SwiftShader's WebGL). Then the what-if preview: an α change reaching the server -> both paths queued to the browser, next to
one bare chunk at the same observation (the preview's floor: it reuses the unsteered chunk).

`--threads-study`: instead, the live rate at 1 and at 2 torch threads (headless and dashboard + Chromium,
sync and async), interleaved in one run: which the dashboard should use on this CPU.

Targets (issue 13): >= 10 steps/s with the browser attached; what-if <= 1 s. Run:
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_dashboard.py [--steps 64] [--rounds 2] [--threads-study]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from app.headless import CHROMIUM, CHROMIUM_ARGS, free_port  # noqa: E402

torch.set_num_threads(1)  # a 2-thread chunk is 8-20x slower on a shared 2-core box (README: Threads)
SPEC = "clamp:L25:1187-@5"


def headless(model, steps: int, execution: str = "sync") -> float:
    from core.experiments.rollout import run_rollout

    out = {}

    def job():  # its own thread, like the dashboard's worker (GL context affinity)
        ro = run_rollout(model, {"suite": "libero_object", "task": 0, "init": 0}, SPEC, steps=steps, seed=0,
                         execution=execution)
        out["rate"] = ro.timing["steps"] / ro.timing["total_s"]

    t = threading.Thread(target=job)
    t.start()
    t.join()
    return out["rate"]


def chromium_cpu_s() -> dict[str, float]:
    """CPU seconds so far of the running Chromium's processes by kind (browser, gpu-process: SwiftShader's
    WebGL, renderer: the page's JS and layout), and of this process ("dashboard"), from /proc."""
    tick, out = os.sysconf("SC_CLK_TCK"), {}
    for pid in [p for p in os.listdir("/proc") if p.isdigit()]:
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").split()  # Chromium rewrites its own
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(pid) == os.getpid():
            kind = "dashboard"
        elif cmd and "chrom" in Path(cmd[0].decode(errors="replace")).name:  # /usr/bin/chromium execs its binary
            kind = next((a.decode().split("=", 1)[1] for a in cmd if a.startswith(b"--type=")), "browser")
        else:
            continue
        out[kind] = out.get(kind, 0.0) + (int(fields[11]) + int(fields[12])) / tick  # utime + stime
    return out


def with_cpu(fn, *args) -> tuple[float, dict[str, float]]:
    """fn(*args) and the cores each kind of process used meanwhile (CPU seconds / wall seconds)."""
    c0, t0 = chromium_cpu_s(), time.perf_counter()
    out = fn(*args)
    c1, wall = chromium_cpu_s(), time.perf_counter() - t0
    return out, {k: (v - c0.get(k, 0.0)) / wall for k, v in c1.items()}


def settle(app) -> None:
    """Wait until the worker has run everything queued (the post-rollout what-if too): the headless
    runner shares the model, and two threads must never run it at once."""
    done = threading.Event()
    app.worker.side("settle", lambda w: None, lambda r, e: done.set())
    assert done.wait(300)


def dashboard_rate(app, period: float, execution: str = "sync") -> float:
    app.scene_period_s = period
    app.controls.execution.value = execution
    app.run()
    assert app.done_event.wait(900), "rollout did not finish"
    ro = app.last[0]
    settle(app)
    return ro.timing["steps"] / ro.timing["total_s"]


def whatif_latency(app, n: int = 5) -> tuple[list[float], list[float]]:
    """(server latencies of n α changes, n bare chunk times at the same observation)."""
    lat, chunk = [], []
    for i in range(n):
        box, done = {}, threading.Event()

        def fn(w):
            obs = w.observation()
            t0 = time.perf_counter()
            app.model.predict_chunk(obs)
            return time.perf_counter() - t0

        app.worker.side("timing", fn, lambda r, e: (box.update(r=r), done.set()))
        done.wait(120)
        chunk.append(box["r"])
        drawn = app.whatif.drawn
        h = next(iter(app.controls._alpha_handles.values()))
        h.value = 5.0 + 0.5 * (i + 1)  # what a slider release does on the server
        t0 = time.time()
        while app.whatif.drawn == drawn and time.time() - t0 < 120:
            time.sleep(0.005)
        lat.append(app.whatif.last_latency_s)
    return lat, chunk


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--threads-study", action="store_true", help="the live rate at 1 vs 2 torch threads")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    from app.server import SCENE_PERIOD_S, Dashboard
    from core.models import load_model

    model = load_model()
    port = free_port()
    app = Dashboard(model, port=port, steps=args.steps, face_budget=8000, export_dir="/tmp/vlalens-bench-dash")
    while "ready" not in app.controls.status.content:
        time.sleep(0.5)
    app.controls.load_spec(SPEC)
    settle(app)
    if args.threads_study:
        return threads_study(app, model, port, args)
    rates: dict[str, list[float]] = {k: [] for k in ("headless", "headless async", "dash", "dash+browser",
                                                     "dash+browser async", "dash+browser unthrottled")}
    cpu: dict[str, list[dict]] = {}
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        for _ in range(args.rounds):
            rates["headless"].append(headless(model, args.steps))
            rates["headless async"].append(headless(model, args.steps, "async"))
            rates["dash"].append(dashboard_rate(app, SCENE_PERIOD_S))
            page = b.new_page(viewport={"width": 1400, "height": 900})
            page.goto(f"http://127.0.0.1:{port}")
            page.locator("canvas").first.wait_for(timeout=120_000)
            time.sleep(5)  # the first SwiftShader frames
            for key, execution in (("dash+browser", "sync"), ("dash+browser async", "async")):
                rate, cores = with_cpu(dashboard_rate, app, SCENE_PERIOD_S, execution)
                rates[key].append(rate)
                cpu.setdefault(key, []).append(cores)
            rates["dash+browser unthrottled"].append(dashboard_rate(app, 0.0))
            if _ == args.rounds - 1:
                lat, chunk = whatif_latency(app)
            page.close()
        b.close()
    app.close()
    load = os.getloadavg()[0]
    med = {k: statistics.median(v) for k, v in rates.items()}
    print(f"load average {load:.1f} on {os.cpu_count()} cores; {args.steps} steps, spec {SPEC}, rounds {args.rounds}")
    for k, v in rates.items():
        print(f"  {k:26s} {med[k]:6.2f} steps/s  ({', '.join(f'{x:.2f}' for x in v)})")
    for key, rounds in cpu.items():
        kinds = sorted({k for r in rounds for k in r})
        print(f"  cores used during {key}: " + ", ".join(
            f"{k} {statistics.median(r.get(k, 0.0) for r in rounds):.2f}" for k in kinds))
    print(f"  ratio dash+browser / headless {med['dash+browser'] / med['headless']:.3f}; "
          f"dash+browser / dash {med['dash+browser'] / med['dash']:.3f}; "
          f"throttled / unthrottled {med['dash+browser'] / med['dash+browser unthrottled']:.3f}; "
          f"async / sync: headless {med['headless async'] / med['headless']:.3f}, "
          f"dash+browser {med['dash+browser async'] / med['dash+browser']:.3f}")
    print(f"  what-if latency (α change -> paths sent) median {statistics.median(lat):.3f} s "
          f"({', '.join(f'{x:.2f}' for x in lat)}); bare chunk median {statistics.median(chunk):.3f} s; "
          f"ratio {statistics.median(lat) / statistics.median(chunk):.2f}")
    print("targets: >= 10 steps/s with the browser attached; what-if <= 1 s (idle 2-core box)")
    return 0


def threads_study(app, model, port: int, args) -> int:
    from playwright.sync_api import sync_playwright

    from app.server import SCENE_PERIOD_S

    rates: dict[tuple[str, int], list[float]] = {}
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = b.new_page(viewport={"width": 1400, "height": 900})
        page.goto(f"http://127.0.0.1:{port}")
        page.locator("canvas").first.wait_for(timeout=120_000)
        time.sleep(5)
        for _ in range(args.rounds):
            for threads in (1, 2):
                torch.set_num_threads(threads)
                for execution in ("sync", "async"):
                    rates.setdefault(("headless " + execution, threads), []).append(
                        headless(model, args.steps, execution))
                    rates.setdefault(("dash+browser " + execution, threads), []).append(
                        dashboard_rate(app, SCENE_PERIOD_S, execution))
        b.close()
    app.close()
    torch.set_num_threads(1)
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; {args.steps} steps, spec {SPEC}, "
          f"rounds {args.rounds}; steps/s at 1 | 2 torch threads (median; rounds)")
    for name in dict.fromkeys(k for k, _ in rates):
        one, two = (statistics.median(rates[name, t]) for t in (1, 2))
        print(f"  {name:22s} {one:6.2f} | {two:6.2f}  (2 / 1: {two / one:.2f}; "
              f"{', '.join(f'{x:.2f}' for x in rates[name, 1])} | {', '.join(f'{x:.2f}' for x in rates[name, 2])})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
