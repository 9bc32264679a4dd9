"""Turn parsed steers into hooks on a HookedVLA, and prompt steers into an instruction."""

from __future__ import annotations

from contextlib import contextmanager

from core.steering.spec import Steer, as_steers


def steer_hooks(model, steers: list[Steer], record: bool = False) -> list[tuple[str, callable]]:
    """All hooks for the steers, validated up front: a bad index fails before anything runs."""
    return [h for s in steers for h in s.hooks(model, record)]


@contextmanager
def apply_steers(model, steers: list[Steer] | str | None):
    """`with apply_steers(model, "clamp:L25:1187@5"):` — hooks active inside, removed after."""
    with model.hooks(steer_hooks(model, as_steers(steers))):
        yield model


def steered_instruction(instruction: str, steers: list[Steer] | str | None) -> str:
    """Prompt steers prepend their text: prompt:"move fast, " + "put the bowl…"."""
    return "".join(s.instruction_prefix for s in as_steers(steers)) + instruction
