"""`blank:image` — an input ablation: the policy reads a uniform mid-grey picture from that camera
(`blank:image2` the wrist camera, `blank:all` every camera) while the simulator runs on unchanged.
What a policy still achieves blind is what it does *without* looking: the control for any claim that it
sees (docs/results/embedded-policy.md)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from core.steering.grammar import SpecError
from core.steering.registry import Steer, register_steer

GREY = 0.5  # images are in [0, 1]: mid-grey, what the saliency maps' grey baseline uses too


@register_steer
@dataclass(frozen=True)
class BlankSteer(Steer):
    camera: str  # a policy camera key suffix ("image", "image2") or "all"

    kind: ClassVar[str] = "blank"
    words: ClassVar[tuple[str, ...]] = ("blank",)
    example: ClassVar[str] = "blank:image"
    alpha: ClassVar[None] = None

    @classmethod
    def parse(cls, word: str, body: str, text: str) -> BlankSteer:
        if not body.replace("_", "").isalnum():
            raise SpecError(f"{text!r}: expected blank:<camera> (image, image2) or blank:all")
        return cls(body)

    def format(self) -> str:
        return f"blank:{self.camera}"

    def validate(self, model) -> None:
        cams = [k.removeprefix("observation.images.") for k in model.info.cameras]
        if self.camera != "all" and self.camera not in cams:
            raise SpecError(f"{self.format()!r}: camera {self.camera!r} is invalid: expected one of "
                            f"{', '.join(cams + ['all'])}")

    def edit_observation(self, obs: dict) -> dict:
        keys = [k for k in obs if k.startswith("observation.images.")
                and (self.camera == "all" or k == f"observation.images.{self.camera}")]
        return {**obs, **{k: obs[k].new_full(obs[k].shape, GREY) for k in keys}}
