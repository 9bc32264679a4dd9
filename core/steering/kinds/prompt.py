"""`prompt:"text"` — the language baseline: the text is prepended to the task instruction."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from core.steering.grammar import SpecError
from core.steering.registry import Steer, register_steer


@register_steer
@dataclass(frozen=True)
class PromptSteer(Steer):
    text: str

    kind: ClassVar[str] = "prompt"
    words: ClassVar[tuple[str, ...]] = ("prompt",)
    example: ClassVar[str] = 'prompt:"quickly "'
    alpha: ClassVar[None] = None

    @classmethod
    def parse(cls, word: str, body: str, text: str) -> PromptSteer:
        if len(body) < 2 or body[0] != '"' or body[-1] != '"':
            raise SpecError(f'{text!r}: prompt text must be in double quotes, e.g. prompt:"move fast, "')
        return cls(body[1:-1])

    def format(self) -> str:
        return f'prompt:"{self.text}"'

    @property
    def instruction_prefix(self) -> str:
        return self.text
