"""Policy camera image (what the policy saw at the latest chunk start) and the instruction it got, with an
optional saliency overlay (core.analysis.saliency) recomputed at new chunks.

A map costs one chunk (attention) to tens of chunks (integrated gradients) and is computed in the rollout's
own thread (it needs the steered model as it acts), so the overlay keeps to a budget: after a map that took
c seconds, the next waits until c / BUDGET seconds have passed, skipping the chunks in between. The rollout
then runs at ≥ 1 − BUDGET of its rate without the overlay, whatever the map costs.
"""

from __future__ import annotations

import html
import time

import numpy as np

BUDGET = 0.25  # at most this share of the rollout's wall time goes to overlay maps
IG_STEPS = 4  # integrated-gradients steps of a live map (the CLI's default is 16)


class CameraPanel:
    def __init__(self, gui, size: int = 128):
        with gui.add_folder("Policy camera"):
            self.image = gui.add_image(np.zeros((size, size, 3), np.uint8), label="policy view", format="jpeg")
            self.overlay = gui.add_checkbox("saliency overlay", False,
                                            hint="where the Effect tab's metric comes from in this image")
            self.method = gui.add_dropdown("map", options=["attention", "occlusion", "gradient"],
                                           initial_value="attention")
            self.caption = gui.add_html("")
            self.text = gui.add_html("<i>no instruction yet</i>")
        self._next_t = 0.0
        self.maps = 0  # overlay maps drawn (tests, benchmark)
        self.overlay.on_update(lambda _: self.caption_text("" if self.overlay.value else None))

    def show(self, frame: np.ndarray | None = None, instruction: str | None = None) -> None:
        if frame is not None:
            self.image.image = frame
        if instruction is not None:
            self.text.content = f"<div style='font-size:12px'><b>instruction:</b> {html.escape(instruction)}</div>"

    def due(self) -> bool:
        """True when the overlay is on and its budget allows a map now."""
        return bool(self.overlay.value) and time.perf_counter() >= self._next_t

    def show_saliency(self, model, obs: dict, metric: str, step: int) -> None:
        """Compute the chosen map at `obs` (the chunk-start observation) and draw it over the image."""
        from core.analysis.saliency import camera_of, frame_saliency, overlay

        method = self.method.value
        t0 = time.perf_counter()
        s = frame_saliency(model, obs, metric, [method], ig_steps=IG_STEPS)
        cost = time.perf_counter() - t0
        self._next_t = time.perf_counter() + cost / BUDGET
        self.image.image = overlay(obs[camera_of(model, None)], s.maps[method])
        self.maps += 1
        self.caption_text(f"{html.escape(method)} map of {html.escape(metric)} at step {step}: {cost:.2f} s; next in "
                      f"≥ {cost / BUDGET:.1f} s (≤ {BUDGET:.0%} of the rollout's time). Checked by deletion with "
                      f"<code>vlalens saliency</code>, not live.")

    def caption_text(self, text: str | None) -> None:
        self.caption.content = "" if not text else f"<div style='font-size:11px;color:#555'>{text}</div>"
        if text is None:
            self._next_t = 0.0
