"""Policy camera image (what the policy saw at the latest chunk start) and the instruction it got, with an
optional saliency overlay (core.analysis.saliency) recomputed at new chunks.

A map costs one chunk (attention) to tens of chunks (integrated gradients) and is computed in the rollout's
own thread (it needs the steered model as it acts), so the overlay keeps to a budget: a chunk start gets a
map only if the rollout's time spent on maps, this one included (at the cost the last map of its kind
took), stays ≤ BUDGET of the rollout's time so far; the chunks in between are skipped. Once a kind's cost
is known the rollout runs at ≥ 1 − BUDGET of its rate without the overlay, whatever the map costs; the
first map of a kind is drawn at once, to measure it.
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
        self._cost: dict[str, float] = {}  # seconds the last map of each kind took
        self._start_t, self._map_s = time.perf_counter(), 0.0  # this rollout's start, its time spent on maps
        self.maps = 0  # overlay maps drawn (tests, benchmark)
        self._grid = None  # the latest map, drawn over each new frame until the next one
        self.overlay.on_update(lambda _: self.caption_text(None))

    def show(self, frame: np.ndarray | None = None, instruction: str | None = None) -> None:
        """A new policy frame (uint8 HWC), under the latest map while the overlay is on (the caption says the
        step it was computed at), and/or the instruction."""
        if frame is not None:
            if self.overlay.value and self._grid is not None:
                import torch

                from core.analysis.saliency import overlay

                frame = overlay(torch.from_numpy(np.ascontiguousarray(frame)).permute(2, 0, 1).float() / 255, self._grid)
            self.image.image = frame
        if instruction is not None:
            self.text.content = f"<div style='font-size:12px'><b>instruction:</b> {html.escape(instruction)}</div>"

    def rollout_started(self) -> None:
        self._start_t, self._map_s = time.perf_counter(), 0.0

    def due(self) -> bool:
        """True when the overlay is on and its budget allows a map now."""
        if not self.overlay.value:
            return False
        c = self._cost.get(self.method.value)
        return c is None or self._map_s + c <= BUDGET * (time.perf_counter() - self._start_t + c)

    def show_saliency(self, model, obs: dict, metric: str, step: int) -> None:
        """Compute the chosen map at `obs` (the chunk-start observation) and draw it over the image."""
        from core.analysis.saliency import camera_of, frame_saliency, overlay

        method = self.method.value
        t0 = time.perf_counter()
        s = frame_saliency(model, obs, metric, [method], ig_steps=IG_STEPS)
        cost = time.perf_counter() - t0
        self._cost[method], self._map_s = cost, self._map_s + cost
        self._grid = s.maps[method]
        self.image.image = overlay(obs[camera_of(model, None)], self._grid)
        self.maps += 1
        self.caption_text(f"{html.escape(method)} map of {html.escape(metric)} at step {step}: {cost:.2f} s; maps "
                          f"take ≤ {BUDGET:.0%} of the rollout's time, other chunks are skipped. Checked by deletion "
                          f"and insertion with <code>vlalens saliency</code>, not live (docs/results/inputs.md).")

    def caption_text(self, text: str | None) -> None:
        self.caption.content = "" if not text else f"<div style='font-size:11px;color:#555'>{text}</div>"
        if text is None:
            self._grid = None
