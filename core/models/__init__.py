"""Model adapters behind one entry point: `load_model(None)` is the embedded SmolVLA-135,
`load_model("HuggingFaceVLA/smolvla_libero")` or `load_model("/path/to/checkpoint")` a real SmolVLA."""

from __future__ import annotations

import json
from pathlib import Path

EMBEDDED = "embedded"


def load_model(name_or_dir: str | None = None, device: str | None = None):
    from core.models.hooked import HookedVLA
    from core.models.smolvla.load import default_device, load_smolvla

    device = device or default_device()
    if name_or_dir in (None, "", EMBEDDED):
        from core.models.embedded.build import materialize

        path, name = str(materialize()), EMBEDDED
    else:
        path, name = name_or_dir, name_or_dir
    policy, pre, post = load_smolvla(path, device)
    extra = Path(path) / "vlalens.json"
    state_keys = json.loads(extra.read_text()).get("state_keys") if extra.exists() else None
    return HookedVLA(policy, pre, post, name=name, device=device, state_keys=state_keys)
