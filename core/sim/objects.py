"""What instructions call the objects of a LIBERO scene: the libero_object groceries, the word for a scene
object, which of them a text names, and an instruction with its object swapped. Plain text, no simulator."""

from __future__ import annotations

import re

# The ten groceries of libero_object (BDDL categories): an instruction naming one that is not in the scene
# is told apart from one that names nothing.
GROCERIES = ("alphabet_soup", "bbq_sauce", "butter", "chocolate_pudding", "cream_cheese", "ketchup", "milk",
             "orange_juice", "salad_dressing", "tomato_sauce")


def object_word(name: str) -> str:
    """What an instruction calls a scene object: 'alphabet_soup_1' -> 'alphabet soup'."""
    base = name.rsplit("_", 1)[0] if name.rsplit("_", 1)[-1].isdigit() else name
    return base.replace("_", " ")


# libero_object's instruction, {object} an object word ("pick up the milk and place it in the basket").
PICK_AND_PLACE = "pick up the {object} and place it in the basket"


def pick_and_place(word: str) -> str:
    """libero_object's instruction for an object word."""
    return PICK_AND_PLACE.replace("{object}", word)


# Evaluation-only observation key: every graspable's offset from the end effector, for metrics such as
# `toward:OBJ`. Models never read it: they read `observation.*` and `task`, and LeRobot's pre-processor drops it.
OFFSETS_KEY = "eval.object_offsets"


def swap_object(text: str, word: str) -> str:
    """`text` with the grocery it names replaced by `word` ("pick up the alphabet soup …" -> "… the milk …");
    ValueError when it names none."""
    old = named_word(text, [object_word(g) for g in GROCERIES])
    if old is None:
        raise ValueError(f"instruction {text!r} names no libero_object grocery to replace by {word!r}")
    return re.sub(rf"\b{re.escape(old)}\b", word, text, count=1, flags=re.IGNORECASE)


def named_word(text: str, words) -> str | None:
    """The longest of `words` that `text` names as whole words (case-insensitive), else None."""
    low = " ".join(re.findall(r"[a-z]+", text.lower()))
    hits = [w for w in words if re.search(rf"\b{re.escape(w)}\b", low)]
    return max(hits, key=len) if hits else None
