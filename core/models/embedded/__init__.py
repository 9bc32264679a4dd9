"""The embedded default policy (SmolVLA-135) and the task it was trained on."""

from __future__ import annotations

import json

from core.paths import ASSETS

EMBEDDED_TASK = ASSETS / "embedded_task.json"


def embedded_task() -> dict:
    """suite, task, init, seed and plain instruction of the embedded policy's main task
    (assets/embedded_task.json); libero_object task 0 if the file is missing."""
    task = {"suite": "libero_object", "task": 0, "init": 0, "seed": 0, "instruction": None}
    if EMBEDDED_TASK.is_file():
        d = json.loads(EMBEDDED_TASK.read_text())
        task.update({k: d[k] for k in task if k in d})
    return task
