"""Policy camera image (what the policy saw at the latest chunk start) and the instruction it got."""

from __future__ import annotations

import html

import numpy as np


class CameraPanel:
    def __init__(self, gui, size: int = 128):
        with gui.add_folder("Policy camera"):
            self.image = gui.add_image(np.zeros((size, size, 3), np.uint8), label="policy view", format="jpeg")
            self.text = gui.add_html("<i>no instruction yet</i>")

    def show(self, frame: np.ndarray | None = None, instruction: str | None = None) -> None:
        if frame is not None:
            self.image.image = frame
        if instruction is not None:
            self.text.content = f"<div style='font-size:12px'><b>instruction:</b> {html.escape(instruction)}</div>"
