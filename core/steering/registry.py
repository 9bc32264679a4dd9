"""The steer contract and the registry of steer kinds (the SAE Lens pattern: `register_sae_class`
/ `get_sae_class` keyed by architecture name; here keyed by the word that starts a steer's spec).

A kind is one module under core/steering/kinds/: a frozen dataclass subclassing `Steer`, decorated
with `@register_steer`. Everything the CLI, sweeps, rollouts and the dashboard do with a steer goes
through the methods below, so no caller needs to know which kinds exist.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import replace
from typing import Callable, ClassVar

from core.steering.grammar import SpecError

HookList = list[tuple[str, Callable]]


class Steer(ABC):
    """One steer. Subclasses are frozen dataclasses with an `alpha` field (float), or `alpha:
    ClassVar[None] = None` for a kind without a strength (a prompt). A class attribute here would
    become a dataclass default and break the subclasses' field order, hence no default."""

    kind: ClassVar[str]  # registry name: "neuron", "random", "prompt", "sae", "concept", …
    words: ClassVar[tuple[str, ...]]  # spec words this kind parses: ("clamp", "add") for "neuron"
    example: ClassVar[str]  # one canonical spec, for error messages and docs
    drawable: ClassVar[bool] = False  # `with_draw` makes a new seeded draw (sweep `draws:`)
    control_for: ClassVar[tuple[str, ...]] = ()  # a drawable kind: the kinds it is the matched random control for
    alpha: float | None

    @classmethod
    @abstractmethod
    def parse(cls, word: str, body: str, text: str) -> Steer:
        """`word:body` (text = the whole steer, for messages) -> a steer; raises SpecError."""

    @abstractmethod
    def format(self) -> str:
        """The canonical spec string: `parse` of it gives back an equal steer."""

    def validate(self, model) -> None:
        """Raise (SpecError, IndexError, ValueError) naming the bad value if this cannot run on `model`."""

    def hooks(self, model, record: bool = False) -> HookList:
        """[(hook point, fn(act, ctx) -> act | None)], validated first. record=True: fns that can
        record what they did keep it in `fn.records` (the dashboard's co-activation)."""
        return []

    def resolve(self, model) -> Steer:
        """The concrete steer this one stands for on `model` (random draws and concept look-ups
        become the neurons they name); concrete kinds return themselves."""
        return self

    def files(self) -> dict[str, list]:
        """Files this steer reads, by role ("sae", "vector"): what a results row's provenance hashes."""
        return {}

    def with_alpha(self, alpha: float) -> Steer:
        return self if self.alpha is None else replace(self, alpha=float(alpha))

    def scaled(self, factor: float) -> Steer:
        """The dashboard's α multiplier."""
        return self if self.alpha is None else self.with_alpha(self.alpha * factor)

    def control(self, draw: int = 0) -> Steer | None:
        """Draw `draw` of this steer's matched random control (same layers, signs, size, α), or None
        when the kind has none: what a sweep's `control:` condition and the what-if's grey paths run.
        Found by registered name: the kind whose `control_for` names this one builds it (`control_of`),
        so "X is the matched control of Y" is written once, on X."""
        for cls in _KINDS.values():
            if self.kind in cls.control_for:
                return cls.control_of(self, int(draw))
        return None

    @classmethod
    def control_of(cls, steer: Steer, draw: int) -> Steer | None:
        """A control kind (`control_for` set): draw `draw` of the matched control of `steer`, or None."""
        raise NotImplementedError(f"steer kind {cls.kind!r} lists control_for={cls.control_for} but no control_of")

    def with_draw(self, draw: int) -> Steer:
        raise SpecError(f"{self.format()!r}: a {self.kind} steer has no random draws")

    @property
    def instruction_prefix(self) -> str:
        """Text prepended to the task instruction (prompt steers)."""
        return ""

    def edit_observation(self, obs: dict) -> dict:
        """The observation the policy reads instead of `obs` (input ablations such as blank:); the
        simulator's own state is never touched. Default: unchanged."""
        return obs

    def __str__(self) -> str:
        return self.format()


_KINDS: dict[str, type[Steer]] = {}  # kind name -> class
_WORDS: dict[str, type[Steer]] = {}  # spec word -> class


def register_steer(cls: type[Steer]) -> type[Steer]:
    """Class decorator: make `cls` parse the spec words it lists. A word or kind name that is already
    taken raises (two kinds must never silently shadow each other)."""
    if not (isinstance(cls, type) and issubclass(cls, Steer)):
        raise TypeError(f"{cls!r} is not a Steer subclass")
    for attr in ("kind", "words", "example"):
        if not getattr(cls, attr, None):
            raise TypeError(f"steer class {cls.__name__} must set {attr!r}")
    taken = [w for w in cls.words if w in _WORDS] + ([cls.kind] if cls.kind in _KINDS else [])
    if taken:
        raise ValueError(f"steer kind {cls.kind!r}: {taken[0]!r} is already registered")
    _KINDS[cls.kind] = cls
    for w in cls.words:
        _WORDS[w] = cls
    return cls


def unregister_steer(kind: str) -> None:
    """Remove a kind (tests that register a toy kind clean up with this)."""
    cls = _KINDS.pop(kind)
    for w in cls.words:
        _WORDS.pop(w, None)


def steer_words() -> list[str]:
    return list(_WORDS)


def steer_kinds() -> dict[str, type[Steer]]:
    return dict(_KINDS)


def steer_class(word: str, text: str = "") -> type[Steer]:
    if word not in _WORDS:
        raise SpecError(f"steer kind {word!r} in {text or word!r}: expected one of {', '.join(steer_words())}, none")
    return _WORDS[word]
