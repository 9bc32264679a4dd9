"""A failure meter: how likely the rollout is to fail, read from the policy's own features at every chunk,
with an alarm threshold calibrated on successful rollouts (SAFE, Gu et al., in its simplest form).

Score: a standardised logistic regression over the pooled residuals of the chosen layers (one row per chunk
start of a `probe collect` table), trained to say "this rollout will fail". Every rollout is scored by a
model that never saw its *init state* (outer folds by init), so the figures are for unseen init states.
The running maximum of a rollout's scores is its meter; it alarms once it crosses a threshold τ.

τ (split conformal over init-state folds): for the rollouts of fold k, τ_k is the ⌈(n+1)(1−ε)⌉-th smallest
meter maximum among the n *successful* rollouts of the other folds (scored out of fold too). A successful
rollout that alarms is a false alarm; for exchangeable rollouts the false-alarm rate is then ≤ ε.
Lead time: steps from a failing rollout's first alarm to its end (the horizon, where the failure is final).
All of it is read up to the step where the shortest successful rollout ends, while every rollout still runs:
past it a failed rollout is only longer, and its length alone would separate it.

Baselines that need no failures to train on: `progress`, how far the rollout lags a steady schedule — the
fraction of the horizon gone minus the task's progress (gripper to the named object, then the object to
the receptacle), from the simulator's positions; and `spread`, the policy's own uncertainty — how much the
action chunk changes across denoising noise draws at the same observation (SAFE's sample-variance
baseline; recorded by a sweep with `features: {spread: N}`, `ChunkSpread`).
"""

from __future__ import annotations

import math

import numpy as np


def failure_features(table, layers=None, group: str = "pooled") -> np.ndarray:
    """[chunks, len(layers) · d_model]: the group's residuals of the chosen layers side by side."""
    layers = table.layers if layers is None else list(layers)
    for l in layers:
        if l not in table.layers:
            raise ValueError(f"layer {l}: the features hold layers {table.layers}")
    return np.concatenate([table.features[f"L{l}.{group}"] for l in layers], axis=1)


def progress_score(labels, horizon: int) -> np.ndarray:
    """The baseline's per-chunk failure score in [−1, 1]: t / horizon − progress / 2, progress in [0, 2]:
    1 − d(gripper, object) / d₀ until the object is grasped, then 1 + 1 − d(object, receptacle) / d₀'."""
    out = np.zeros(len(labels))
    for rid, g in labels.groupby("rollout_id", sort=False):
        eef = g[["eef_pos_x", "eef_pos_y", "eef_pos_z"]].to_numpy()
        obj = g[["object_pos_x", "object_pos_y", "object_pos_z"]].to_numpy()
        goal = g[["goal_pos_x", "goal_pos_y", "goal_pos_z"]].to_numpy()
        reach = np.linalg.norm(eef - obj, axis=1)
        carry = np.linalg.norm(obj - goal, axis=1)
        held = np.maximum.accumulate(g["grasped"].to_numpy().astype(bool))
        p = np.where(held, 2 - carry / max(carry[0], 1e-6), 1 - reach / max(reach[0], 1e-6)).clip(0, 2)
        out[g.index.to_numpy()] = g["step"].to_numpy() / horizon - p / 2
    return out


class ChunkSpread:
    """`run_rollout(on_chunk=...)`: at every chunk start, the chunk again under `draws` noise draws of its own
    generator (the rollout's noise is untouched) in one batched pass; `spread[step]` = the std across draws,
    averaged over the chunk's actions and action dimensions (real action units)."""

    def __init__(self, model, draws: int = 4, seed: int = 0):
        import torch

        if model.info.noise_shape is None:
            raise ValueError(f"{model.info.name} does not denoise: it has no chunk spread (draws needs a flow-matching policy)")
        if not 2 <= int(draws) <= 64:
            raise ValueError(f"draws={draws!r} is invalid: expected an integer in [2, 64]")
        self.model, self.draws = model, int(draws)
        self.generator = torch.Generator().manual_seed(int(seed))
        self.spread: dict[int, float] = {}

    def __call__(self, obs: dict, step: int) -> None:
        import torch

        n = self.draws
        batch = {k: ([v[0]] * n if isinstance(v, (list, tuple)) else v.expand(n, *v.shape[1:]).contiguous()
                     if isinstance(v, torch.Tensor) else v) for k, v in obs.items()}
        noise = torch.randn((n, *self.model.info.noise_shape), generator=self.generator).to(self.model.device)
        chunks = np.asarray(self.model.predict_chunk(batch, step=step, noise=noise))
        self.spread[int(step)] = float(chunks.std(axis=0).mean())


def running_max(score: np.ndarray, rid: np.ndarray) -> np.ndarray:
    out = np.empty_like(score, dtype=float)
    for r in dict.fromkeys(rid):
        m = rid == r
        out[m] = np.maximum.accumulate(score[m])
    return out


def conformal_threshold(calibration_maxima, eps: float) -> float:
    """The ⌈(n+1)(1−ε)⌉-th smallest maximum (inf when n is too small for ε: never alarm)."""
    x = np.sort(np.asarray(calibration_maxima, dtype=float))
    k = math.ceil((len(x) + 1) * (1 - eps))
    return float(x[k - 1]) if 1 <= k <= len(x) else math.inf


def out_of_fold_scores(X, failed, rid, init, folds: int = 5, seed: int = 0) -> np.ndarray:
    """Per-chunk failure probability, each rollout scored by a model trained on other init states only."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.model_selection import GridSearchCV, GroupKFold
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    n_inits = len(set(init))
    if n_inits < 3:
        raise ValueError(f"the failure meter needs rollouts from at least 3 init states, got {n_inits}")
    score = np.zeros(len(failed))
    for train, test in GroupKFold(n_splits=min(folds, n_inits)).split(X, failed, init):
        if len(set(failed[train])) < 2:  # no failure (or no success) to learn from in this fold
            score[test] = float(failed[train][0])
            continue
        inner = list(GroupKFold(n_splits=min(3, len(set(init[train])))).split(X[train], failed[train], init[train]))
        est = make_pipeline(StandardScaler(), LogisticRegression(max_iter=500))
        search = GridSearchCV(est, {"logisticregression__C": [1e-4, 1e-3, 1e-2, 1e-1]}, cv=inner, scoring="roc_auc")
        search.fit(X[train], failed[train])
        score[test] = search.predict_proba(X[test])[:, 1]
    return score


def evaluate_meter(score, labels, eps: float, folds: int = 5, at_step: int | None = None) -> dict:
    """ROC-AUC of the rollouts' meter maxima (failed vs not) with a rollout-bootstrap CI, and with the
    conformal τ per init fold: the realised false-alarm rate, the detection rate and the median lead time.
    Everything is read up to step `at_step` (default: the shortest successful rollout's last chunk start), when
    every rollout still runs: later, a failed rollout is simply longer, and its length alone would tell."""
    from sklearn.metrics import roc_auc_score
    from sklearn.model_selection import GroupKFold

    labels = labels.reset_index(drop=True)
    if at_step is None:
        ok = labels[labels["success"].astype(bool)]
        at_step = int(ok.groupby("rollout_id")["step"].max().min()) if len(ok) else int(labels["step"].max())
    keep = (labels["step"] <= at_step).to_numpy()
    labels, score = labels[keep].reset_index(drop=True), np.asarray(score, dtype=float)[keep]
    rid, init = labels["rollout_id"].to_numpy(), labels["init"].to_numpy()
    meter = running_max(score, rid)
    ends = labels.assign(meter=meter).groupby("rollout_id", sort=False).agg(
        meter=("meter", "last"), failed=("success", lambda s: not bool(s.iloc[0])), init=("init", "first"),
        steps=("steps", "first"))
    y, m = ends["failed"].to_numpy(), ends["meter"].to_numpy()
    if len(set(y)) < 2:
        raise ValueError("the failure meter needs failed and successful rollouts: every rollout here "
                         + ("failed" if y.all() else "succeeded"))
    auc = float(roc_auc_score(y, m))
    rng = np.random.default_rng(0)
    reps = []
    for _ in range(1000):
        i = rng.integers(0, len(y), len(y))
        if len(set(y[i])) == 2:
            reps.append(roc_auc_score(y[i], m[i]))
    false_alarms, detected, lead = [], [], []
    ids = ends.index.to_numpy()
    for cal, test in GroupKFold(n_splits=min(folds, len(set(ends["init"])))).split(m, y, ends["init"]):
        tau = conformal_threshold(m[cal][~y[cal]], eps)
        for j in test:
            g = labels[rid == ids[j]]
            crossed = np.flatnonzero(meter[rid == ids[j]] > tau)
            if not y[j]:
                false_alarms.append(len(crossed) > 0)
            else:
                detected.append(len(crossed) > 0)
                if len(crossed):
                    lead.append(int(ends["steps"].iloc[j]) - int(g["step"].iloc[crossed[0]]))
    lo, hi = np.percentile(reps, [2.5, 97.5]) if reps else (math.nan, math.nan)
    return dict(roc_auc=auc, roc_auc_ci=(float(lo), float(hi)), eps=eps, at_step=at_step,
                false_alarm_rate=float(np.mean(false_alarms)) if false_alarms else math.nan,
                n_successes=int((~y).sum()), detection_rate=float(np.mean(detected)) if detected else math.nan,
                n_failures=int(y.sum()), median_lead_steps=float(np.median(lead)) if lead else math.nan,
                n_init_states=int(len(set(init))))


def fit_failure(table, layers=None, group: str = "pooled", eps: float = 0.1, folds: int = 5, horizon: int | None = None,
                seed: int = 0) -> dict:
    """The failure meter on a probe table, against the progress baseline (and the spread baseline where the
    table has `chunk_spread`): {"features": evaluate_meter(...), "progress": ..., ["spread": ...,] "scores":
    per-chunk scores}."""
    labels = table.labels.reset_index(drop=True)
    failed = ~labels["success"].to_numpy().astype(bool)
    X = failure_features(table, layers, group)
    score = out_of_fold_scores(X, failed, labels["rollout_id"].to_numpy(), labels["init"].to_numpy(), folds, seed)
    horizon = horizon or int(labels["steps"].max())
    base = progress_score(labels, horizon)
    out = {"features": evaluate_meter(score, labels, eps, folds), "progress": evaluate_meter(base, labels, eps, folds),
           "scores": score, "baseline_scores": base, "layers": table.layers if layers is None else list(layers),
           "group": group}
    if "chunk_spread" in labels and labels["chunk_spread"].notna().all():
        out["spread"] = evaluate_meter(labels["chunk_spread"].to_numpy(), labels, eps, folds)
    return out


# ----- a saved meter, read live ----------------------------------------------------------------

def fit_meter(table, layers=None, group: str = "pooled", eps: float = 0.1, folds: int = 5, C: float = 1e-2,
              scores=None) -> dict:
    """The meter to run live: a logistic regression on every rollout of the table, and τ the conformal
    threshold over the successful rollouts' out-of-fold meter maxima (what `evaluate_meter` calibrates on).
    `scores`: those out-of-fold per-chunk scores when fit_failure already computed them. Returns {"mean", "scale", "coef": arrays, "intercept", "tau", "eps", "layers", "group", "report"}."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.preprocessing import StandardScaler

    labels = table.labels.reset_index(drop=True)
    failed = ~labels["success"].to_numpy().astype(bool)
    layers = table.layers if layers is None else list(layers)
    X = failure_features(table, layers, group)
    rid = labels["rollout_id"].to_numpy()
    if scores is None:
        scores = out_of_fold_scores(X, failed, rid, labels["init"].to_numpy(), folds)
    oof = running_max(np.asarray(scores, dtype=float), rid)
    last = labels.assign(m=oof, failed=failed).groupby("rollout_id", sort=False).agg(m=("m", "last"), failed=("failed", "first"))
    tau = conformal_threshold(last.loc[~last["failed"], "m"], eps)
    scaler = StandardScaler().fit(X)
    clf = LogisticRegression(C=C, max_iter=500).fit(scaler.transform(X), failed)
    return {"mean": scaler.mean_, "scale": scaler.scale_, "coef": clf.coef_[0], "intercept": float(clf.intercept_[0]),
            "tau": tau, "eps": eps, "layers": layers, "group": group, "policies": list(table.policies),
            "report": evaluate_meter(oof, labels, eps, folds)}


def save_meter(meter: dict, path) -> None:
    """PATH.safetensors (mean, scale, coef) + PATH.json (the rest), each written tmp + rename."""
    import json
    import os
    from pathlib import Path

    import torch
    from safetensors.torch import save_file

    p = Path(path).with_suffix(".safetensors")
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.tmp")
    save_file({k: torch.as_tensor(np.asarray(meter[k], dtype=np.float32)) for k in ("mean", "scale", "coef")}, str(tmp))
    os.replace(tmp, p)
    info = {k: meter[k] for k in ("intercept", "tau", "eps", "layers", "group", "policies", "report") if k in meter}
    js = p.with_suffix(".json")
    tmp = js.with_name(f".{js.name}.tmp")
    tmp.write_text(json.dumps(info, indent=1, default=float))
    os.replace(tmp, js)


def load_meter(path) -> dict:
    import json
    from pathlib import Path

    from safetensors.torch import load_file

    p = Path(path).with_suffix(".safetensors")
    if not p.exists() or not p.with_suffix(".json").exists():
        raise FileNotFoundError(f"failure meter {str(path)!r}: expected {p.name} and {p.with_suffix('.json').name} "
                                f"(from `vlalens probe failure DIR --save PATH`)")
    return {**{k: v.numpy() for k, v in load_file(str(p)).items()}, **json.loads(p.with_suffix(".json").read_text())}


def check_meter_policy(meter: dict, model) -> None:
    """A meter reads one policy's features: refuse it on another (its scores would mean nothing there). A
    meter saved before meters recorded their policy, or a model built in memory, is not checked."""
    from core.hashes import policy_sha256

    fitted, here = meter.get("policies") or [], policy_sha256(model)
    if fitted and here and here not in fitted:
        raise ValueError(f"failure meter fitted on policy {', '.join(h[:12] for h in fitted)}; this model's weights are "
                         f"{here[:12]} ({model.info.name}): fit a meter on this policy's rollouts (`vlalens probe failure`)")


def meter_score(meter: dict, row: dict) -> float:
    """The failure probability of one chunk start from a FeatureRecorder row ("L{l}.{group}" tensors)."""
    x = np.concatenate([np.asarray(row[f"L{l}.{meter['group']}"], dtype=np.float64) for l in meter["layers"]])
    z = float(((x - meter["mean"]) / meter["scale"]) @ meter["coef"] + meter["intercept"])
    return 0.5 * (1 + math.tanh(z / 2))  # the logistic, without exp's overflow


class LiveMeter:
    """A saved meter beside a running rollout: at each chunk start the policy's own prefix pass is recorded
    (core.analysis.probes.FeatureRecorder) and scored. Only the first pass at a chunk-start step is the
    policy's: a what-if or an overlay pass at the same step comes after it (in async mode they wait for it)."""

    def __init__(self, meter: dict, model, sim):
        from core.analysis.probes import FeatureRecorder

        check_meter_policy(meter, model)
        self.meter = meter
        self.recorder = FeatureRecorder(model, sim, meter["layers"])
        self.scores: dict[int, float] = {}
        self._waiting: list[int] = []
        self.peak = 0.0

    def __enter__(self):
        self.recorder.__enter__()
        return self

    def __exit__(self, *exc):
        return self.recorder.__exit__(*exc)

    def read(self, step: int, chunk_start: bool) -> dict:
        """After control step `step`: {"risk": the running maximum so far, "tau", "alarm": risk > tau}."""
        if chunk_start:
            self._waiting.append(step)
        for k in list(self._waiting):
            row = next((r for r in self.recorder.rows if r["step"] == k), None)
            if row is not None and all(f"L{l}.{self.meter['group']}" in row for l in self.meter["layers"]):
                self.scores[k] = meter_score(self.meter, row)
                self.peak = max(self.peak, self.scores[k])
                self._waiting.remove(k)
        return {"risk": self.peak, "tau": self.meter["tau"], "alarm": self.peak > self.meter["tau"]}
