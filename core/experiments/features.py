"""A sweep's recorded features as a probe dataset: `features/<id>.safetensors` (core.analysis.probes.
FeatureRecorder, written by the sweep workers) joined with the store's rollouts and steps."""

from __future__ import annotations

import numpy as np

from core.analysis.probes import ProbeTable, chunk_labels


def probe_table(store_root, conditions=None) -> ProbeTable:
    """The probe dataset of a sweep run with `features:` (core.experiments.store layout); `conditions`: only
    the rollouts of these sweep conditions (default: all)."""
    import pandas as pd
    from safetensors.torch import load_file

    from core.experiments.store import ResultStore

    store = ResultStore(store_root)
    rollouts, steps = store.rollouts(), store.steps()
    files = sorted((store.root / "features").glob("*.safetensors"))
    if rollouts is None or not files:
        raise ValueError(f"{store_root}: no rollouts with features (run a sweep whose file has features: {{layers: [...]}})")
    if conditions:
        unknown = set(conditions) - set(rollouts["condition"])
        if unknown:
            raise ValueError(f"conditions {sorted(unknown)}: the store holds {', '.join(sorted(set(rollouts['condition'])))}")
        rollouts = rollouts[rollouts["condition"].isin(conditions)]
    rows, feats = [], {}
    by_id = rollouts.set_index("rollout_id")
    for f in files:
        rid = f.stem
        if rid not in by_id.index or pd.notna(by_id.at[rid, "error"]):  # a failed rollout: no labels
            continue
        t = load_file(str(f))
        r = by_id.loc[rid]
        lab = chunk_labels(steps[steps["rollout_id"] == rid].sort_values("step"), t["step"].numpy().clip(0),
                           t["object_pos"][:, 2].numpy(), t["eef_pos"][:, 2].numpy(), bool(r["success"]), str(r["named"]))
        n = len(t["step"])
        where = {f"{k}_{c}": t[k][:, i].numpy() for k in ("eef_pos", "object_pos", "goal_pos") for i, c in enumerate("xyz")}
        if "spread" in t:  # the sweep's features.spread: the chunk-spread baseline
            where["chunk_spread"] = t["spread"].numpy()
        rows.append(pd.DataFrame({"rollout_id": rid, "init": int(r["init"]), "condition": r["condition"],
                                  "spec": r["spec"], "steps": int(r["steps"]), "step": t["step"].numpy(), **lab, **where}))
        for k, v in t.items():
            if k.startswith("L"):
                feats.setdefault(k, []).append(v.float().numpy()[:n])
    kept = by_id.loc[[r["rollout_id"].iloc[0] for r in rows]]
    policies = tuple(sorted(set(kept["policy_sha256"].dropna()) - {""})) if "policy_sha256" in kept else ()
    return ProbeTable(pd.concat(rows, ignore_index=True), {k: np.concatenate(v) for k, v in feats.items()}, policies)
