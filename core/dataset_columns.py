"""Fields of a recorded LeRobot dataset's frames, read cheaply (the demonstrations that training, the SAE
collection and the vision phase read)."""

from __future__ import annotations

import numpy as np


def column(ds, key: str) -> np.ndarray:
    """One field of every frame of a LeRobot dataset, read without the rest of each row: iterating the
    dataset's own column decodes every frame's camera images too (minutes for a recipe's four datasets)."""
    return np.asarray(ds.hf_dataset.select_columns([key])[key])
