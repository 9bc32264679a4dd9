"""Turn parsed steers into hooks on a HookedVLA, and prompt steers into an instruction."""

from __future__ import annotations

from contextlib import contextmanager

from core.steering.spec import Steer, as_steers


def steer_hooks(model, steers: list[Steer], record: bool = False) -> list[tuple[str, callable]]:
    """All hooks for the steers, validated up front: a bad index fails before anything runs."""
    return [h for s in steers for h in s.hooks(model, record)]


def check_spec(model, spec: str) -> None:
    """Raise naming the bad steer and value: what `vlalens rollout --steer` checks before it runs (the hooks
    of every steer, built and thrown away: layers, neurons, features, SAE dirs, vectors, concepts)."""
    from core.steering.spec import SpecError, parse_spec

    for s in parse_spec(spec):
        try:
            steer_hooks(model, [s])
        except (ValueError, IndexError, KeyError, OSError) as e:
            raise SpecError(f"{s.format()!r}: {e}") from None


@contextmanager
def apply_steers(model, steers: list[Steer] | str | None):
    """`with apply_steers(model, "clamp:L25:1187@5"):` — hooks active inside, removed after."""
    with model.hooks(steer_hooks(model, as_steers(steers))):
        yield model


def steered_instruction(instruction: str, steers: list[Steer] | str | None) -> str:
    """Prompt steers prepend their text: prompt:"move fast, " + "put the bowl…"."""
    return "".join(s.instruction_prefix for s in as_steers(steers)) + instruction


def steered_observation(obs: dict, steers: list[Steer] | str | None) -> dict:
    """The observation as the steers' input edits leave it (blank: greys a camera)."""
    for s in as_steers(steers):
        obs = s.edit_observation(obs)
    return obs
