"""The instruction contrast each action metric is read against: one table for `vlalens attribute` and the
dashboard's effect list, so that both rank neurons for "vertical" against the same pair of words.

A contrast is (+, −): two templates with {t} for the base task, or plain prefixes ("quickly "). The two
prompts must tokenise to the same length (attribution patching pairs positions one to one), so each
metric lists candidate pairs, best first: the embedded task's own manner words (what the embedded
policy was trained on, assets/embedded_task.json) or core.sae.pairs' phrasings, then pairs of
equal-length words for a tokeniser that splits the first ones unevenly (a byte-level tokeniser:
"quickly" is 7 bytes, "slowly" 6). `contrast_for(metric, model)` picks the first that aligns.
"""

from __future__ import annotations

import json
import re

from core.paths import ASSETS
from core.sae.pairs import AXES

_TASK = json.loads((ASSETS / "embedded_task.json").read_text())
_HIGH, _LOW = _TASK["manner_words"]["height"]  # ", lifting it high", ", keeping it low"

CONTRASTS: dict[str, list[tuple[str, str]]] = {
    "speed": [AXES["fast_slow"][0], ("fast {t}", "slow {t}")],  # ("quickly {t}", "slowly {t}") first
    "vertical": [("{t}" + _HIGH, "{t}" + _LOW), AXES["high_low"][0], ("{t}, up high", "{t}, down low")],
    "gripper": [AXES["open_close"][0], ("open the gripper, {t}", "shut the gripper, {t}")],
}
DEFAULT_CONTRAST = CONTRASTS["speed"][0]


def _manners() -> tuple[list[str], list[str]]:
    """Known manner phrases: prefixes (core.sae.collect) and suffixes (the embedded task's height words)."""
    from core.sae.collect import MANNERS

    return sorted([m for m in MANNERS if m], key=len, reverse=True), sorted([_HIGH, _LOW], key=len, reverse=True)


def base_instruction(task: str) -> str:
    """The instruction without a recorded manner phrase ("quickly pick up …, lifting it high" -> "pick up …")."""
    text = task.strip()
    prefixes, suffixes = _manners()
    for p in prefixes:
        if text.startswith(p):
            text = text[len(p):]
            break
    for s in suffixes:
        if text.endswith(s):
            text = text[: -len(s)]
            break
    return text


def object_contrast(word: str) -> tuple[str, str]:
    """The instruction naming scene object `word` (+) against the task's own (−): `toward:OBJ`'s contrast.
    Names of unequal token length ("milk" vs "alphabet soup") do not pair positions one to one: CAA
    directions (means over positions) take them, attribution patching refuses them (check_aligned)."""
    return ("{t|" + word.replace("_", " ") + "}", "{t}")


def _fill(template: str, base: str) -> str:
    """One contrast template on the base instruction: {t}, {t|OBJ} (its object replaced by OBJ), or a prefix."""
    m = re.fullmatch(r"(.*)\{t\|([^}]+)\}(.*)", template)
    if m:
        from core.sim.objects import swap_object

        return m.group(1) + swap_object(base, m.group(2).strip().replace("_", " ")) + m.group(3)
    return template.format(t=base) if "{t}" in template else template + base


def contrast_prompts(task: str, contrast=None) -> tuple[str, str]:
    """(+, −) instructions: templates with {t} (AXES style) or {t|OBJ} (the task's object replaced by OBJ), or
    plain prefixes ("quickly ", "slowly ")."""
    pos, neg = contrast or DEFAULT_CONTRAST
    base = base_instruction(task)
    return _fill(pos, base), _fill(neg, base)


def contrast_for(metric: str, model=None, task: str | None = None) -> tuple[str, str]:
    """The metric's contrast: its first candidate whose two prompts (on `task`, default the embedded
    task's instruction) tokenise to the same length with `model`'s tokeniser (no model: the first).
    `toward:OBJ`: the instruction naming OBJ against the task's own (object_contrast)."""
    if metric.startswith("toward:"):
        return object_contrast(metric.split(":", 1)[1])
    if metric not in CONTRASTS:
        raise ValueError(f"metric {metric!r}: expected one of {', '.join(sorted(CONTRASTS))} or toward:OBJ")
    candidates = CONTRASTS[metric]
    if model is None:
        return candidates[0]
    tok = model.language_weights().tokenizer
    for pair in candidates:
        pos, neg = contrast_prompts(task or _TASK["instruction"], pair)
        if len(tok(pos)["input_ids"]) == len(tok(neg)["input_ids"]):
            return pair
    return candidates[0]
