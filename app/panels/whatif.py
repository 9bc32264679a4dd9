"""What-if preview view: the steered and the unsteered predicted eef paths in 3D (core.experiments.whatif
computes them), each point coloured by the predicted gripper command, plus a one-line summary. With
"random controls" > 0 the spec's matched random controls (same layers, signs, size) are drawn in black:
a steer whose path moves no further than theirs is not specific."""

from __future__ import annotations

import html

import numpy as np

# With / without the spec / matched random: near-black, since a light grey vanished on LIBERO's grey floor.
STEERED, BASE, CONTROL = (255, 120, 0), (60, 110, 220), (30, 30, 30)
OPEN, CLOSE = np.array([40, 200, 60]), np.array([200, 30, 160])  # gripper command −1 open … +1 close


def gripper_colors(cmd: np.ndarray) -> np.ndarray:
    """[n, 3] uint8: green for open (−1) through magenta for close (+1)."""
    t = (np.clip(np.asarray(cmd, float), -1, 1)[:, None] + 1) / 2
    return np.round(OPEN * (1 - t) + CLOSE * t).astype(np.uint8)


def _grip_text(cmd) -> str:
    i = next((i for i, c in enumerate(cmd) if c > 0), None)
    return "stays open" if i is None else f"closes at +{i}"


def _segments(path: np.ndarray) -> np.ndarray:
    return np.stack([path[:-1], path[1:]], axis=1)  # [n, 2, 3]


class WhatIfView:
    def __init__(self, server, gui, root: str = "/whatif"):
        self.server, self.root = server, root
        self.summary = gui.add_html("<div id='vlalens-whatif' style='font:11px monospace'><i>what-if: move an α "
                                    "to see the steered (orange) and unsteered (blue) predicted paths</i></div>")
        self.random_controls = gui.add_number("random controls", 0, min=0, max=5, step=1,
                                       hint="N matched random controls of the spec: black what-if paths (one chunk each) and, "
                                            "in compare, N more rollouts ranked against")
        self.drawn = 0  # paths drawn so far (tests, benchmark)
        self.last = None  # (WhatIf, step) last drawn
        self.last_latency_s = None  # spec change seen by the server -> paths queued to the clients

    def draw(self, res, step: int | None, latency_s: float | None = None) -> None:
        with self.server.atomic():
            for name, path, grip, color in (("base", res.base_path, res.base_gripper, BASE),
                                            ("steered", res.steered_path, res.steered_gripper, STEERED)):
                self.server.scene.add_line_segments(f"{self.root}/{name}/line", _segments(path), color,
                                                    thickness=3.0, thickness_units="screen")
                self.server.scene.add_point_cloud(f"{self.root}/{name}/grip", path[1:], gripper_colors(grip),
                                                  point_size=0.007, point_shape="circle")
            self.server.scene.remove_by_name(f"{self.root}/control")
            for i, path in enumerate(res.control_paths):
                self.server.scene.add_line_segments(f"{self.root}/control/{i}", _segments(path), CONTROL,
                                                    thickness=2.5, thickness_units="screen")
        self.drawn += 1
        self.last, self.last_latency_s = (res, step), latency_s
        step_txt = "" if step is None else f" at step {step}"
        lat = "" if latency_s is None else f" · {latency_s * 1000:.0f} ms"
        self.summary.content = (
            f"<div id='vlalens-whatif' style='font:11px monospace;overflow-wrap:anywhere'><b>what-if{step_txt}</b>"
            f" <span style='color:rgb{STEERED}'>■ steered</span> vs <span style='color:rgb{BASE}'>■ unsteered</span>"
            f" (same noise): end points {res.divergence() * 100:.1f} cm apart; gripper: steered "
            f"{_grip_text(res.steered_gripper)}, unsteered {_grip_text(res.base_gripper)}; {len(res.base)} steps, "
            f"{res.wall_s:.2f} s compute{lat}{self._control_text(res)}<br>"
            f"<span style='color:#888'>{html.escape(res.spec)}</span></div>")

    @staticmethod
    def _control_text(res) -> str:
        if not res.control_paths:
            return ""
        cm = ", ".join(f"{d * 100:.1f}" for d in res.control_divergences())
        return (f"<br><span style='color:rgb{CONTROL}'>■ matched random</span> ({len(res.control_paths)}): end points "
                f"{cm} cm from unsteered")

    def clear(self) -> None:
        self.server.scene.remove_by_name(self.root)
