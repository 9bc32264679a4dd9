"""Does the policy look at the object it is told to fetch?

For every init state and every object an instruction can name, the episode's first observation with that
instruction, and its occlusion map (core.analysis.saliency) of `toward:OBJ`: how much greying each image
cell slows the chunk's approach to the named object. Against it, the cell in which the policy's camera
shows that object (`LiberoSim.image_points`, the body origin: evaluation only). A policy that grounds the
name in the image slows most when the named object's own cell is grey — its rank in the map is 1 — and
the top cell moves with the name; a policy that does not look, or looks at the scene but not at the name,
puts the named object's cell at a random rank (mean (cells + 1) / 2) or at another object's.
"""

from __future__ import annotations

import numpy as np


def object_cell(point, g: int) -> int | None:
    """The g×g grid cell (row * g + col) an image point (x, y in [0, 1], y down) falls in; None outside."""
    x, y = float(point[0]), float(point[1])
    if not (0 <= x < 1 and 0 <= y < 1):
        return None
    return int(y * g) * g + int(x * g)


def grounding(model, inits, objects=None, suite: str = "libero_object", task: int = 0, camera: str | None = None,
              noise_seed: int = 0, baseline: str = "grey", log=None):
    """One row per (init state, named object): the named object's cell, its rank in the occlusion map of
    toward:OBJ (1 = greying it slows the approach most), the map's top cell and whether that is the named
    object's or another object's. `objects`: scene names (default: every graspable)."""
    import pandas as pd

    from core.analysis.saliency import camera_of, frame_saliency
    from core.sim.libero import policy_sim
    from core.sim.objects import object_word, pick_and_place

    inits = list(inits)
    sim = policy_sim(model.info, suite, task, inits[0], seed=0)
    rows = []
    try:
        objects = list(sim.graspables if objects is None else objects)
        bad = [o for o in objects if o not in sim.graspables]
        if bad:
            raise ValueError(f"objects: {bad[0]!r} is invalid: expected names from {', '.join(sim.graspables)}")
        camera = camera_of(model, camera)
        cam = camera.removeprefix("observation.images.")
        for init in inits:
            for obj in objects:
                sim.instruct(pick_and_place(object_word(obj)))
                sim.reset(init=init, seed=0)
                obs = sim.observation(render=True)
                obs["task"] = [sim.instruction]
                fs = frame_saliency(model, obs, f"toward:{object_word(obj)}", ["occlusion"], camera,
                                    noise_seed=noise_seed, baseline=baseline)
                m = fs.maps["occlusion"]
                g = m.shape[0]
                cells = {o: object_cell(p, g) for o, p in sim.image_points(cam).items() if o in sim.graspables}
                order = list(np.argsort(-m.ravel(), kind="stable"))
                own, top = cells[obj], int(order[0])
                others = {c for o, c in cells.items() if o != obj and c is not None and c != own}
                rows.append(dict(init=init, named=obj, cell=own, rank=None if own is None else order.index(own) + 1,
                                 top=top, top_is_named=top == own, top_is_other=top in others, cells=g * g,
                                 toward=fs.metric, drop_named=None if own is None else float(m.ravel()[own]),
                                 drop_top=float(m.ravel()[top])))
                if log:
                    r = rows[-1]
                    log(f"[grounding] init {init} {object_word(obj)}: its cell {r['cell']} ranks {r['rank']} of {r['cells']}")
    finally:
        sim.close()
    return pd.DataFrame(rows)


def grounding_summary(rows) -> dict:
    """P(top cell = the named object's) and P(= another object's) with Wilson intervals, beside chance
    (1 / cells), and the named cell's mean rank with a bootstrap interval beside chance ((cells + 1) / 2)."""
    from core.experiments.stats import wilson

    seen = rows[rows["rank"].notna()]
    n, cells = len(seen), int(rows["cells"].iloc[0])
    k_named, k_other = int(seen["top_is_named"].sum()), int(seen["top_is_other"].sum())
    ranks = seen["rank"].to_numpy(dtype=float)
    rng = np.random.default_rng(0)
    boot = [rng.choice(ranks, len(ranks)).mean() for _ in range(2000)] if n else [np.nan]
    return dict(n=n, out_of_view=int(len(rows) - n), cells=cells,
                top_is_named=k_named / n if n else np.nan, top_is_named_ci=wilson(k_named, n),
                top_is_other=k_other / n if n else np.nan, top_is_other_ci=wilson(k_other, n),
                chance_top=1 / cells, mean_rank=float(ranks.mean()) if n else np.nan,
                mean_rank_ci=tuple(float(x) for x in np.percentile(boot, [2.5, 97.5])), chance_rank=(cells + 1) / 2)
