"""What the policy knows, layer by layer: activation datasets from rollouts and linear probes on them.

A sweep with `features: {layers: [...]}` records, at every chunk start of every rollout, the mean residual
(`vlm.L{l}.resid_pre`, the point directions steer) over each position group (text / image / state tokens,
and all of them pooled), beside where the gripper, the named object and the receptacle are at that moment
(evaluation only: labels, never policy inputs). core.experiments.features.probe_table joins that with
the rollout's own step table into one row per chunk with its labels (`chunk_labels`):

    gripper_closed  the last gripper command closes (LIBERO: >= 0)
    grasped         the named object is lifted > 3 cm above where it started, with the gripper closed
    phase           approach (nothing grasped yet, gripper open) / grasp (closed, not lifted yet) /
                    carry (grasped) / release (after a carry, not grasped any more)
    eef_z, speed    the gripper's height (m) and its mean step over the chunk's 8 actions (mm/step)
    named           the object the instruction names
    success         the rollout's outcome

`fit_probes` fits one probe per label, layer and group (scikit-learn, standardised; the regularisation is
chosen by an inner cross-validation and the score measured by an outer one, both split by rollout, never
by frame) and beside it the same probe on a control task (Hewitt & Liang): every rollout given another
rollout's label sequence, so the labels keep their marginal and their structure in time but lose their
tie to the activations; fitted at the regularisation its probe chose (the same probe complexity).
Selectivity = score − control score.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from core.models.hooks import hook_name

GROUPS = ("text", "image", "state", "pooled")
# label -> "class" (accuracy) or "reg" (R²)
LABELS = {"gripper_closed": "class", "grasped": "class", "phase": "class", "eef_z": "reg", "speed": "reg",
          "named": "class", "success": "class"}
PHASES = ("approach", "grasp", "carry", "release")
LIFTED_M = 0.03


class FeatureRecorder:
    """Within the block, the first VLM prefix pass at each control step leaves one row: the step, where the
    gripper, the named object and the receptacle are, and per layer and group the mean residual over the
    group's valid tokens (a group the model lacks: zeros). Later passes at the same step (a what-if, the
    chunk spread's draws) are not the policy's own and are skipped. For one rollout at a time (batch 1);
    the hooks only read."""

    def __init__(self, model, sim, layers, hook: str = "resid_pre"):
        for l in layers:
            model.check_layer("vlm", l)
        self.model, self.sim, self.layers, self.hook = model, sim, sorted(set(layers)), hook
        self.rows: list[dict] = []
        self._block = None
        self._skip = False

    def __enter__(self):
        names = [hook_name("vlm", l, self.hook) for l in self.layers]
        self._block = self.model.hooks([(n, self._grab) for n in names], editing=False)
        self._block.__enter__()
        return self

    def __exit__(self, *exc):
        return self._block.__exit__(*exc)

    def _grab(self, act, ctx):
        from core.analysis.directions import position_mask

        step = -1 if ctx.step is None else int(ctx.step)
        if ctx.layer == self.layers[0]:
            self._skip = bool(self.rows) and self.rows[-1]["step"] == step
        if self._skip:
            return
        if ctx.layer == self.layers[0]:
            target = self.sim.named or self.sim.objects_of_interest[0]
            self.rows.append({"step": step,
                              "object_pos": torch.as_tensor(self.sim.object_poses()[target][0], dtype=torch.float32),
                              "goal_pos": torch.as_tensor(self.sim.receptacle_point(), dtype=torch.float32),
                              "eef_pos": torch.as_tensor(self.sim.eef_pos, dtype=torch.float32)})
        row = self.rows[-1]
        a = act[0].detach().float()
        for g in GROUPS:
            mask = position_mask(self.model, "all" if g == "pooled" else g, a.shape[0], ctx.pad_mask)[0]
            row[f"L{ctx.layer}.{g}"] = a[mask].mean(0) if mask.any() else torch.zeros(a.shape[-1])

    def tensors(self) -> dict[str, torch.Tensor]:
        """{"step", "object_pos", "goal_pos", "eef_pos": [chunks, 3], "L{l}.{group}": [chunks, d_model] (fp16)},
        what the store saves. `object_pos`: the named object's; `goal_pos`: the receptacle's contain point."""
        if not self.rows:
            return {}
        out = {"step": torch.tensor([r["step"] for r in self.rows])}
        for key in self.rows[0]:
            if key != "step":
                out[key] = torch.stack([r[key] for r in self.rows])
                out[key] = out[key].half() if key.startswith("L") else out[key]
        return out


def chunk_labels(steps, start_steps, object_z, eef_z, success: bool, named: str) -> dict[str, np.ndarray]:
    """The labels (module doc) of the chunks that start at `start_steps` of one rollout whose step table is
    `steps` (core.experiments.rollout: the state after each step); `object_z`, `eef_z`: the named object's
    and the gripper's height at each chunk start (the first: before any action)."""
    cmd = steps["gripper_cmd"].to_numpy()
    eef = steps[["eef_x", "eef_y", "eef_z"]].to_numpy()
    start_steps = np.asarray(start_steps)
    closed = np.array([cmd[k - 1] >= 0 if k > 0 else False for k in start_steps])
    speed = []
    for k in start_steps:
        seg = eef[max(k - 1, 0): k + 8]
        speed.append(1000 * np.linalg.norm(np.diff(seg, axis=0), axis=1).mean() if len(seg) > 1 else np.nan)
    lifted = np.asarray(object_z) - object_z[0] > LIFTED_M
    grasped = closed & lifted
    phase, carried = [], False
    for c, g in zip(closed, grasped):
        carried = carried or g
        phase.append("carry" if g else "release" if carried else "grasp" if c else "approach")
    n = len(start_steps)
    return {"gripper_closed": closed, "grasped": grasped, "phase": np.array(phase), "eef_z": np.asarray(eef_z, dtype=float),
            "speed": np.array(speed), "named": np.array([named] * n), "success": np.array([bool(success)] * n)}


@dataclass
class ProbeTable:
    """One row per chunk: `labels` (a DataFrame: rollout_id, init, condition, step and the LABELS) and
    `features` {"L{l}.{group}": [rows, d_model] float32}."""

    labels: "pd.DataFrame"  # noqa: F821
    features: dict[str, np.ndarray]
    policies: tuple[str, ...] = ()  # the sha256 of the weights the rollouts ran (a meter keeps it)

    @property
    def layers(self) -> list[int]:
        return sorted({int(k.split(".")[0][1:]) for k in self.features})


def control_labels(y: np.ndarray, groups: np.ndarray, seed: int = 0) -> np.ndarray:
    """Hewitt & Liang's control task for rollouts: rollout i gets the label sequence of another rollout
    (a random derangement), stretched to its length. Marginal and time structure kept, tie to the
    activations cut."""
    rng = np.random.default_rng(seed)
    ids = list(dict.fromkeys(groups))
    if len(ids) < 2:
        raise ValueError("a control task needs at least 2 rollouts")
    while True:
        perm = rng.permutation(len(ids))
        if not np.any(perm == np.arange(len(ids))):
            break
    out = np.empty_like(y)
    seq = {g: y[groups == g] for g in ids}
    for i, g in enumerate(ids):
        src = seq[ids[perm[i]]]
        n = int((groups == g).sum())
        out[groups == g] = src[np.round(np.linspace(0, len(src) - 1, n)).astype(int)]
    return out


def _estimator(kind: str):
    from sklearn.linear_model import LogisticRegression, Ridge
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    if kind == "class":
        return make_pipeline(StandardScaler(), LogisticRegression(max_iter=300)), {"logisticregression__C": [1e-3, 1e-2, 1e-1, 1]}
    return make_pipeline(StandardScaler(), Ridge()), {"ridge__alpha": [1, 10, 100, 1000]}


def _score(kind, y, pred) -> float:
    if kind == "class":
        return float(np.mean(y == pred))
    ss = float(((y - y.mean()) ** 2).sum())
    return 1 - float(((y - pred) ** 2).sum()) / ss if ss > 0 else float("nan")


def rollout_folds(groups, folds: int):
    """(train, test) index pairs of a GroupKFold over `groups` (rollout ids): no rollout on both sides."""
    from sklearn.model_selection import GroupKFold

    groups = np.asarray(groups)
    n = len(set(groups))
    if n < 2:
        raise ValueError(f"cross-validation by rollout needs at least 2 rollouts, got {n}")
    return list(GroupKFold(n_splits=min(folds, n)).split(np.zeros(len(groups)), groups=groups))


def cross_validated(X, y, groups, kind: str, folds: int = 5, fixed: list | None = None):
    """Out-of-fold predictions of a probe: outer folds by rollout; the regularisation chosen inside each
    training fold by folds of its own rollouts, or `fixed` (one value per outer fold: the control task is
    fitted at the regularisation its probe chose, the same probe complexity). Returns (predictions, the
    regularisation per fold)."""
    from sklearn.base import clone
    from sklearn.model_selection import GridSearchCV

    est, grid = _estimator(kind)
    (param, values), = grid.items()
    pred = np.empty(len(y), dtype=y.dtype if kind == "class" else float)
    chosen = []
    for i, (train, test) in enumerate(rollout_folds(groups, folds)):
        if kind == "class" and len(set(y[train])) < 2:  # one class only in this fold: predict it
            pred[test] = y[train][0]
            chosen.append(None)
            continue
        if fixed is not None and fixed[i] is not None:
            model = clone(est).set_params(**{param: fixed[i]}).fit(X[train], y[train])
            chosen.append(fixed[i])
        else:
            model = GridSearchCV(est, {param: values}, cv=rollout_folds(groups[train], 3),
                                 scoring="accuracy" if kind == "class" else "r2").fit(X[train], y[train])
            chosen.append(model.best_params_[param])
        pred[test] = model.predict(X[test])
    return pred, chosen


def rollout_bootstrap(kind, y, pred, groups, n_boot: int = 1000, seed: int = 0) -> tuple[float, float]:
    """95 % interval of the score, resampling whole rollouts (frames of one rollout are not independent)."""
    rng = np.random.default_rng(seed)
    ids = np.array(list(dict.fromkeys(groups)))
    where = {g: np.flatnonzero(groups == g) for g in ids}
    reps = []
    for _ in range(n_boot):
        idx = np.concatenate([where[g] for g in rng.choice(ids, len(ids))])
        reps.append(_score(kind, y[idx], pred[idx]))
    lo, hi = np.nanpercentile(reps, [2.5, 97.5])
    return float(lo), float(hi)


def fit_probes(table: ProbeTable, labels=None, layers=None, groups=GROUPS, folds: int = 5, seed: int = 0,
               log=None) -> "pd.DataFrame":  # noqa: F821
    """Per label, layer and group: the probe's cross-validated score with its rollout-bootstrap CI, the
    control task's, and selectivity. Rows of a label that takes one value only are skipped."""
    import pandas as pd

    labels = list(labels or LABELS)
    for name in labels:
        if name not in LABELS:
            raise ValueError(f"label {name!r}: expected one of {', '.join(LABELS)}")
    layers = table.layers if layers is None else list(layers)
    for l in layers:
        if l not in table.layers:
            raise ValueError(f"layer {l}: the features hold layers {table.layers}")
    rid = table.labels["rollout_id"].to_numpy()
    out = []
    for name in labels:
        kind = LABELS[name]
        y = table.labels[name].to_numpy()
        keep = ~pd.isna(y) if kind == "reg" else np.ones(len(y), bool)
        y, g = (y[keep].astype(float) if kind == "reg" else y[keep].astype(str)), rid[keep]
        if len(set(y)) < 2:
            continue
        y_ctl = control_labels(y, g, seed)
        chance = (float(pd.Series(y).value_counts(normalize=True).max()) if kind == "class" else 0.0)
        for l in layers:
            for grp in groups:
                X = table.features[f"L{l}.{grp}"][keep]
                if not np.any(X):
                    continue  # the model has no such tokens
                pred, chosen = cross_validated(X, y, g, kind, folds)
                pred_c, _ = cross_validated(X, y_ctl, g, kind, folds, fixed=chosen)
                score, ctl = _score(kind, y, pred), _score(kind, y_ctl, pred_c)
                lo, hi = rollout_bootstrap(kind, y, pred, g, seed=seed)
                clo, chi = rollout_bootstrap(kind, y_ctl, pred_c, g, seed=seed)
                out.append(dict(label=name, metric="accuracy" if kind == "class" else "R2", layer=l, group=grp,
                                score=score, ci_low=lo, ci_high=hi, control=ctl, control_ci_low=clo,
                                control_ci_high=chi, selectivity=score - ctl, majority=chance,
                                n_rows=len(y), n_rollouts=len(set(g)), regularisation=str(chosen)))
                if log:
                    log(f"[probe] {name} L{l} {grp}: {score:.3f} [{lo:.3f}, {hi:.3f}], control {ctl:.3f}")
    return pd.DataFrame(out)


def probe_direction(table: ProbeTable, label: str, group: str, layers=None, positive=None):
    """A binary probe's axis as a Direction (core.analysis.directions): per layer the logistic weight mapped
    back to residual units, scaled to the classes' mean difference along it, so `dir:` can steer along it.
    `positive`: the class it points to (default: True / the second class in sorted order)."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.preprocessing import StandardScaler

    from core.analysis.directions import Direction

    y = table.labels[label].to_numpy().astype(str)
    classes = sorted(set(y))
    positive = str(positive) if positive is not None else ("True" if "True" in classes else classes[-1])
    if positive not in classes:
        raise ValueError(f"--positive {positive!r}: label {label!r} takes {', '.join(classes)}")
    target = y == positive
    if target.all() or not target.any():
        raise ValueError(f"label {label!r} is {positive!r} in every row or in none: no axis to draw")
    vectors, flat = {}, []
    for l in table.layers if layers is None else layers:
        X = table.features[f"L{l}.{group}"]
        scaler = StandardScaler().fit(X)
        clf = LogisticRegression(max_iter=300, C=0.1).fit(scaler.transform(X), target)
        w = clf.coef_[0] / scaler.scale_
        if not np.linalg.norm(w) > 0:  # the group's residual never varies here (the same text at layer 0)
            flat.append(l)
            continue
        u = w / np.linalg.norm(w)
        gap = float((X[target].mean(0) - X[~target].mean(0)) @ u)
        vectors[l] = torch.tensor(u * gap, dtype=torch.float32)
    if not vectors:
        raise ValueError(f"group {group!r}: its residuals never vary at layers {flat}: no axis to draw")
    return Direction(vectors, {}, "resid_pre", "probe", f"probe:{label}={positive}", (positive, "rest"),
                     "all" if group == "pooled" else group, {"n": len(y), "source": "probe table"},
                     {"rollouts": int(table.labels["rollout_id"].nunique()), "constant_layers": flat})


def probe_figure(results, label: str):
    """Plotly: one label's probe score per layer, a line per position group, its control task dashed and the
    selectivity (score − control) shaded between them."""
    import plotly.graph_objects as go

    rows = results[results["label"] == label]
    if rows.empty:
        raise ValueError(f"label {label!r}: the results hold {', '.join(sorted(set(results['label'])))}")
    colours = {"text": "#1f77b4", "image": "#ff7f0e", "state": "#2ca02c", "pooled": "#7f7f7f"}
    fig = go.Figure()
    for group, g in rows.groupby("group", sort=False):
        g = g.sort_values("layer")
        c = colours.get(group, "#333")
        fig.add_scatter(x=g["layer"], y=g["control"], mode="lines", line=dict(color=c, dash="dash", width=1),
                        name=f"{group} control", legendgroup=group, showlegend=False)
        fig.add_scatter(x=g["layer"], y=g["score"], mode="lines+markers", line=dict(color=c, width=2),
                        fill="tonexty", name=group, legendgroup=group,
                        error_y=dict(type="data", symmetric=False, array=g["ci_high"] - g["score"],
                                     arrayminus=g["score"] - g["ci_low"], thickness=1))
    metric = rows["metric"].iloc[0]
    # Two short title lines: one long line was clipped in the dashboard's narrow Analyse rail.
    fig.update_layout(height=300, margin=dict(t=50, b=30, l=40, r=10), template="plotly_white", xaxis_title="layer",
                      yaxis_title=metric, title=dict(text=f"{label}<br><sup>probe solid · control dashed · shaded = "
                                                           f"selectivity</sup>", font=dict(size=14)))
    return fig
