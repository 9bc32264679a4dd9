"""The results store of sweeps: one parquet part per finished rollout, written atomically, plus
compactions. A sweep killed at any point (SIGKILL included) leaves only whole rows behind.

    parts/rollouts/<id>.parquet  one results row per finished rollout (the row is written last)
    parts/steps/<id>.parquet     its per-step table
    poses/<id>.parquet           body poses for replay (a side file, never compacted)
    features/<id>.safetensors    residuals at chunk starts for probes (a side file, never compacted)
    rollouts.parquet, steps.parquet   compactions of the parts
"""

from __future__ import annotations

import os
from pathlib import Path

from core.experiments.provenance import FIELDS as PROVENANCE

ROW_COLUMNS = ["rollout_id", "model", "suite", "task", "init", "seed", "instruction", "spec", "resolved", "alpha",
               "condition", "control", "draw", "steps", "success", "mean_disp", "max_height", "open_ratio",
               "open_steps", "closed_steps", "named", "placed", "object_lift", "close_offset", "close_height", "wall_s", "target_speed",
               "tracking_error", "alpha_mean", "out_of_reach", "error", "code_version", "fired", *PROVENANCE, "node"]


# Fixed column types: a failed rollout's nulls must not change a part file's schema.
DTYPES = {"task": "Int64", "init": "Int64", "seed": "Int64", "alpha": "float64", "draw": "Int64", "steps": "Int64",
          "success": "boolean", "mean_disp": "float64", "max_height": "float64", "open_ratio": "float64",
          "open_steps": "Int64", "closed_steps": "Int64", "wall_s": "float64", "object_lift": "float64",
          "close_offset": "float64", "close_height": "float64",
          "target_speed": "float64", "tracking_error": "float64", "alpha_mean": "float64", "out_of_reach": "boolean",
          **{k: "string" for k in ("rollout_id", "model", "suite", "instruction", "spec", "resolved", "condition", "named", "placed",
                                   "control", "error", "code_version", "fired", *PROVENANCE, "node")}}


MEASURED = ("steps", "success", "mean_disp", "max_height", "open_ratio", "open_steps", "closed_steps", "wall_s")
# Which object the instruction named and which one ended in the receptacle (scene names; null: none).
OBJECTS = ("named", "placed")
# Where a pick went wrong (core.experiments.rollout.GraspMeter); null where no object was named.
GRASP = ("object_lift", "close_offset", "close_height")
# What a target: controller reports (core.steering.kinds.target); null for every other rollout.
CONTROLLED = ("target_speed", "tracking_error", "alpha_mean", "out_of_reach")


def results_row(rollout_id: str, model: str, suite: str, task: int, init: int, seed: int, spec: str,
                alpha: float | None = None, condition: str = "", control: str | None = None, draw: int | None = None,
                instruction: str | None = None, version: str | None = None, rollout=None) -> dict:
    """The one builder of a results row (ROW_COLUMNS), for `vlalens sweep`, compare and the multiplier
    sweep: what defines the rollout and, given the finished `rollout` (core.experiments.rollout.Rollout),
    what it measured, which hooks fired, the concrete spec that ran and what it was computed with."""
    import json

    row = dict(rollout_id=rollout_id, model=model, suite=suite, task=task, init=init, seed=seed,
               instruction=instruction or "", spec=spec, resolved="", alpha=alpha, condition=condition,
               control=control, draw=draw, error=None, code_version=version or code_version(), fired="{}")
    if rollout is not None:
        m = rollout.metrics
        row.update({k: m[k] for k in MEASURED}, **{k: m.get(k) for k in CONTROLLED + OBJECTS + GRASP}, instruction=rollout.instruction,
                   fired=json.dumps(rollout.fired, sort_keys=True), resolved=rollout.resolved or "",
                   **(rollout.provenance or {}))
    return row


def code_version() -> str:
    """`git describe` of the repo when it has commits, else the installed package version."""
    import subprocess
    from importlib.metadata import PackageNotFoundError, version

    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True, text=True, timeout=10,
                             cwd=Path(__file__).resolve().parent)
        if out.returncode == 0 and out.stdout.strip():
            return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    try:
        return f"vlalens-{version('vlalens')}"
    except PackageNotFoundError:
        return "unknown"


# ----- the results store ---------------------------------------------------------------------------

def _write_atomic(df, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    df.to_parquet(tmp, index=False)
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)  # atomic on POSIX: readers see the old file or the new one, never half


class ResultStore:
    def __init__(self, root: str | Path):
        self.root = Path(root)

    def _read(self, kind: str):
        """Compacted file ∪ parts; a rollout's part overrides its compacted copy (a rerun, or a compaction
        killed between its rename and its part deletions)."""
        import pandas as pd

        main = self.root / f"{kind}.parquet"
        parts = [pd.read_parquet(p) for p in sorted((self.root / "parts" / kind).glob("*.parquet"))]
        frames = [f for f in parts if len(f)]
        if main.exists():
            old = pd.read_parquet(main)
            ids = set().union(*(set(f["rollout_id"]) for f in frames)) if frames else set()
            frames.insert(0, old[~old["rollout_id"].isin(ids)])
        if not frames:
            return None
        return pd.concat(frames, ignore_index=True)

    def rollouts(self):
        return self._read("rollouts")

    def steps(self):
        return self._read("steps")

    def done_ids(self, include_failed: bool = True) -> set[str]:
        df = self.rollouts()
        if df is None:
            return set()
        return set(df["rollout_id"] if include_failed else df.loc[df["error"].isna(), "rollout_id"])

    def write(self, row: dict, steps_df=None, poses_df=None, features=None) -> None:
        import pandas as pd

        rid = row["rollout_id"]
        if features:
            from safetensors.torch import save_file

            path = self.root / "features" / f"{rid}.safetensors"
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
            save_file({k: v.contiguous() for k, v in features.items()}, str(tmp))
            os.replace(tmp, path)
        if steps_df is not None:
            _write_atomic(steps_df, self.root / "parts" / "steps" / f"{rid}.parquet")
        if poses_df is not None:
            _write_atomic(poses_df, self.root / "poses" / f"{rid}.parquet")
        df = pd.DataFrame([{k: row.get(k) for k in ROW_COLUMNS}]).astype(DTYPES)
        _write_atomic(df, self.root / "parts" / "rollouts" / f"{rid}.parquet")

    def compact(self) -> None:
        """Fold the parts into rollouts.parquet / steps.parquet. Crash-safe: the merged file replaces the
        old one atomically before any part is deleted; reading dedupes parts already folded in."""
        import pandas as pd

        for p in self.root.rglob(".*.tmp"):  # half-written files of a killed run
            p.unlink(missing_ok=True)
        for kind in ("steps", "rollouts"):  # steps first: a row in rollouts.parquet implies its steps
            parts = sorted((self.root / "parts" / kind).glob("*.parquet"))
            if not parts:
                continue
            new = pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True)
            main = self.root / f"{kind}.parquet"
            if main.exists():
                old = pd.read_parquet(main)
                new = pd.concat([old[~old["rollout_id"].isin(set(new["rollout_id"]))], new], ignore_index=True)
            if kind == "rollouts":
                new = new.drop_duplicates("rollout_id", keep="last")
            _write_atomic(new, main)
            for p in parts:
                p.unlink(missing_ok=True)
