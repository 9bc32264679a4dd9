"""Train the SmolVLA-135 action expert on scripted demonstrations, on a CPU, in under an hour.

The VLM is frozen and so is the state projection (a fixed random map): then nothing trainable
feeds the prefix, and its per-layer K/V — the only thing the expert reads from the VLM — can be
computed once per training frame (core/training/cache.py). Each step then runs only the action expert, through LeRobot's own
`denoise_step` (the inference path), with LeRobot's flow-matching loss: x_t = t·noise + (1−t)·actions,
target u_t = noise − actions, t ~ Beta(1.5, 1).
"""

from __future__ import annotations

import json
import math
import time
import types
from contextlib import contextmanager, nullcontext
from pathlib import Path

import numpy as np
import torch

from core.dataset_columns import column
from core.hashes import sha256_file
from core.models.embedded.build import ACTION_DIM
from core.models.smolvla.denoise import sdpa_attention
from core.training import train_only
from core.training.cache import _collate, cache_rows, frame_states, prefix_phase, with_state_token


def dataset_stats(datasets) -> dict:
    """Mean/std (and min/max) of state and action over all datasets, as LeRobot stores them."""
    out = {}
    for key in ("observation.state", "action"):
        x = torch.as_tensor(np.concatenate([column(ds, key) for ds in datasets])).float()
        out[key] = {"mean": x.mean(0), "std": x.std(0).clamp_min(1e-3), "min": x.min(0).values,
                    "max": x.max(0).values}
    return out


@contextmanager
def fused_attention(policy):
    """Within the block the expert's attention is `sdpa_attention`; always restored, even on error. An
    isolated training step is 1.18x faster with it (benchmarks/bench_bf16.py --step), though the one full
    run measured no faster than eager (README)."""
    vwe = policy.model.vlm_with_expert
    before = vars(vwe).get("eager_attention_forward")  # nested blocks restore what the outer one set
    vwe.eager_attention_forward = types.MethodType(sdpa_attention, vwe)
    try:
        yield
    finally:
        if before is None:
            del vwe.eager_attention_forward
        else:
            vwe.eager_attention_forward = before


def flow_matching_loss(policy, cache, targets, pad, rows, noise, t, states=None) -> torch.Tensor:
    """LeRobot SmolVLA's loss on cached prefixes: mean squared error of the predicted velocity against
    noise − actions, over the real (unpadded) actions and action dimensions. `states` (every cached frame's,
    `frame_states`): the state token is computed anew from them, so the state projection trains."""
    kv, mask = _collate(cache, rows)
    if states is not None:
        kv = with_state_token(policy, kv, mask, states[rows])
    actions = targets[rows]
    t = t[:, None, None]
    x_t = t * noise + (1 - t) * actions
    v_t = policy.model.denoise_step(prefix_pad_masks=mask, past_key_values=kv, x_t=x_t, timestep=t[:, 0, 0])
    err = ((v_t - (noise - actions)) ** 2)[..., :ACTION_DIM]
    keep = pad[rows][:, :, None].float()
    return (err * keep).sum() / (keep.sum() * err.shape[-1])


def trainable_parameters(policy):
    inner = policy.model
    mods = [inner.vlm_with_expert.lm_expert, inner.action_in_proj, inner.action_out_proj,
            inner.action_time_mlp_in, inner.action_time_mlp_out]
    if policy.config.train_state_proj:
        mods.append(inner.state_proj)
    return [p for m in mods for p in m.parameters()]


def train_expert(policy, cache, targets, pad, steps: int, batch: int = 32, lr: float = 3e-4, seed: int = 0,
                 log=None, fused: bool = True, states=None) -> list[float]:
    """AdamW with LeRobot SmolVLA's betas/eps/weight decay and grad clip, cosine decay after warm-up.
    `cache` as `pad_cache` returns it, or a list of such parts; `fused`: through `sdpa_attention` (bf16 autocast on top of it was
    measured slower than fp32: benchmarks/bench_bf16.py --step)."""
    cfg = policy.config
    inner = policy.model
    params = trainable_parameters(policy)
    opt = torch.optim.AdamW(params, lr=lr, betas=cfg.optimizer_betas, eps=cfg.optimizer_eps,
                            weight_decay=cfg.optimizer_weight_decay)
    warmup = max(1, steps // 20)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: min(1.0, (s + 1) / warmup) * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, s / steps)))))
    g = torch.Generator().manual_seed(seed)
    n = cache_rows(cache)
    losses = []
    train_only(inner, params)
    with fused_attention(policy) if fused else nullcontext():
        for step in range(steps):
            rows = torch.randint(0, n, (batch,), generator=g).tolist()
            noise = torch.randn((batch, *targets.shape[1:]), generator=g)
            t = torch.distributions.Beta(1.5, 1.0).sample((batch,)) * 0.999 + 0.001
            loss = flow_matching_loss(policy, cache, targets, pad, rows, noise, t, states)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, cfg.optimizer_grad_clip_norm)
            opt.step()
            sched.step()
            losses.append(loss.item())
            if log:
                log(step, losses[-1])
    inner.eval()
    for p in params:
        p.requires_grad_(False)
    return losses


def export(policy, stats: dict, meta: dict, out_dir: Path) -> Path:
    """assets/embedded: expert weights in fp16 plus meta.json (normalisation stats, config, provenance)."""
    from safetensors.torch import save_file

    from core.models.embedded.build import trainable_state

    out_dir.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().half().contiguous() for k, v in trainable_state(policy).items()}
    save_file(state, str(out_dir / "expert.safetensors"))
    digest = sha256_file(out_dir / "expert.safetensors")
    (out_dir / "expert.safetensors.sha256").write_text(f"{digest}  expert.safetensors\n")
    meta = {**meta, "stats": {k: {s: v.tolist() for s, v in d.items()} for k, d in stats.items()},
            "created": time.strftime("%Y-%m-%d %H:%M:%S")}
    (out_dir / "meta.json").write_text(json.dumps(meta, indent=1))
    return out_dir / "expert.safetensors"


def vision_frames(datasets) -> tuple[torch.Tensor, np.ndarray, np.ndarray, np.ndarray]:
    """The freshly rendered frames of recorded datasets with their point labels, every camera that has them
    (core.training.demos.LABELS: the agent view's `label.points`, the wrist's `label.wrist_points`): images
    [N, 3, H, W] in [0, 1], points [N, C, 2], a global episode index [N] (for splitting by episode) and the
    camera key of each image [N]."""
    from core.training.demos import LABELS

    images, points, episode, camera, offset = [], [], [], [], 0
    for ds in datasets:
        fresh = column(ds, "observation.camera_fresh").reshape(-1).astype(bool)
        eps = column(ds, "episode_index")
        labelled = {key: cam for key, cam in LABELS.items()
                    if key in ds.features and f"observation.images.{cam}" in ds.features}
        shown = {cam: [] for cam in labelled.values()}
        for i in np.flatnonzero(fresh):  # each frame read once, every camera's image taken from it
            item = ds[int(i)]
            for cam, out in shown.items():
                out.append(item[f"observation.images.{cam}"])
        for key, cam in labelled.items():
            images += shown[cam]
            points.append(column(ds, key).astype(np.float32)[fresh].reshape(int(fresh.sum()), -1, 2))
            episode.append(eps[fresh] + offset)
            camera.append(np.full(int(fresh.sum()), cam))
        offset += int(eps.max()) + 1
    return torch.stack(images), np.concatenate(points), np.concatenate(episode), np.concatenate(camera)


def vision_phase(policy, datasets, work: Path, recipe, log=None) -> dict:
    """Train the vision tower on the datasets' fresh frames (core.training.vision), or load what an earlier
    run of the same recipe on the same datasets (their recorded provenance) saved in `work` (the phase is
    resumable). Returns its report."""
    from dataclasses import asdict

    from safetensors.torch import load_file, save_file
    from transformers import AutoTokenizer

    from core.training.vision import tower_parameters, train_vision

    weights, report_path = work / "vision.safetensors", work / "vision.json"
    tower = {id(p) for p in tower_parameters(policy)}
    names = [n for n, p in policy.named_parameters() if id(p) in tower]  # what the phase trains, by name
    recorded = [json.loads(f.read_text()) if (f := Path(ds.root) / "vlalens_record.json").exists() else {}
                for ds in datasets]
    if weights.exists() and report_path.exists():
        report = json.loads(report_path.read_text())
        if report["recipe"] == asdict(recipe) and report.get("datasets") == recorded:
            policy.load_state_dict(load_file(str(weights)), strict=False)
            return {**report, "weights_sha256": sha256_file(weights), "resumed": True}
    words = {tuple(r.get("point_words", ())) for r in recorded}
    if len(words) != 1 or not next(iter(words)) or any("label.points" not in ds.features for ds in datasets):
        raise ValueError("the vision phase needs datasets recorded with label.points of one scene (vlalens "
                         "record-demos of this version, one suite and task); or pass --vision-steps 0")
    words = list(next(iter(words)))
    images, points, episode, camera = vision_frames(datasets)
    tok = AutoTokenizer.from_pretrained(policy.config.vlm_model_name)
    report = {**train_vision(policy, tok, images, points, episode, words, recipe, log=log, camera=camera),
              "datasets": recorded}
    params = dict(policy.named_parameters())
    work.mkdir(parents=True, exist_ok=True)
    save_file({n: params[n].detach().contiguous() for n in names}, str(weights))
    report_path.write_text(json.dumps(report, indent=1))
    return {**report, "weights_sha256": sha256_file(weights)}


def init_stats(init: Path) -> dict:
    """The normalisation statistics checkpoint `init` was trained with (its meta.json), as tensors."""
    from core.models.embedded.build import meta_stats

    meta_file = init / "meta.json"
    stats = meta_stats(json.loads(meta_file.read_text())) if meta_file.exists() else {}
    if not stats:
        raise ValueError(f"--init {init} has no normalisation stats in meta.json: expected a `vlalens train-embedded --out` dir")
    return stats


def warm_start(policy, init: Path, expect: dict) -> dict:
    """Load the trainable expert of checkpoint `init` (the parts train_expert trains) into `policy`. `expect`:
    the meta.json entries (seed, state_dim, vision recipe) the two runs must share, or the expert would continue
    on other inputs than it was trained on."""
    from safetensors.torch import load_file

    weights = init / "expert.safetensors"
    if not weights.exists():
        raise ValueError(f"--init {init} has no expert.safetensors: expected a `vlalens train-embedded --out` dir")
    meta = json.loads((init / "meta.json").read_text()) if (init / "meta.json").exists() else {}
    have = {"seed": meta.get("recipe", {}).get("seed"), "state_dim": meta.get("state_dim"),
            "vision": (meta.get("vision") or {}).get("recipe") if isinstance(meta.get("vision"), dict) else None}
    for k, v in expect.items():
        if have[k] != v:
            raise ValueError(f"--init {init} was trained with {k} {have[k]!r}, this run has {v!r}: expected the same")
    shipped = load_file(str(weights))
    train = {id(p) for p in trainable_parameters(policy)}
    names = [n for n, p in policy.named_parameters() if id(p) in train]
    lacking = [n for n in names if n not in shipped]
    if lacking:
        raise ValueError(f"--init {init} does not fit this recipe's expert: it lacks {lacking[:3]}")
    params = dict(policy.named_parameters())
    with torch.no_grad():
        for n in names:
            if shipped[n].shape != params[n].shape:
                raise ValueError(f"--init {init} does not fit this recipe's expert: {n} is "
                                 f"{tuple(shipped[n].shape)}, expected {tuple(params[n].shape)}")
            params[n].copy_(shipped[n].float())
    return {"from": str(init), "expert_sha256": sha256_file(weights),
            "steps_before": meta.get("recipe", {}).get("steps", 0) + ((meta.get("init") or {}).get("steps_before") or 0),
            "loss_last50_before": meta.get("loss_last50")}


def train_embedded(work: Path, out_dir: Path, suite: str, task: int, episodes: int, steps: int, batch: int = 32,
                   seed: int = 0, image_stride: int = 8, frame_stride: int = 2,
                   datasets: list[Path] | None = None, fused: bool = True, vision=None,
                   init: Path | None = None, cache_only: list[Path] | None = None, state_proj: str = "fixed") -> dict:
    """The whole recipe: scripted demos -> LeRobotDataset(s) -> [vision tower] -> cached prefixes -> expert
    -> assets. `datasets`: already recorded ones (e.g. by parallel `vlalens record-demos`); else record here.
    `vision`: a core.training.vision.VisionRecipe to train the tower first (needs datasets with
    `label.points`); None keeps it random and frozen (the older recipe). `init`: a checkpoint dir of the same
    recipe whose expert the training continues from (a warm start, recorded in meta.json as `init`), with the
    init's normalisation stats. `steps` 0 runs the phases up to the cached prefixes and returns; `cache_only`
    (with steps 0): cache only these of `datasets` — statistics and vision tower still from all of them, so
    two processes can cache halves of one recipe — and [] stops after the vision tower. `state_proj`: "fixed"
    (a random map, frozen: the older recipes) or "trained" (through the frozen VLM, as SmolVLA trains it; the
    cache is the same either way)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.factory import make_pre_post_processors
    from tqdm import tqdm

    from core.models.embedded.build import build_policy
    from core.training.demos import record
    from core.sim.libero import LiberoSim

    work = Path(work)
    t0 = time.time()
    if not datasets:
        bar = tqdm(total=episodes, desc="scripted demos")
        record(work / "dataset", suite, task, episodes, seed=seed, image_stride=image_stride,
               progress=lambda st: bar.update(1) or bar.set_postfix(attempts=st["attempts"]))
        bar.close()
        datasets = [work / "dataset"]
    wanted = None if cache_only is None else {Path(d).resolve() for d in cache_only}
    if wanted is not None:
        given = {Path(d).resolve() for d in datasets}
        bad = [str(d) for d in cache_only if Path(d).resolve() not in given]
        if steps != 0 or bad:
            raise ValueError(f"cache_only={bad or cache_only!r} is invalid: expected steps 0 and datasets among "
                             f"{[str(d) for d in datasets]}")
    dss = [LeRobotDataset(f"vlalens/{suite}_{task}", root=Path(d)) for d in datasets]
    # Each dataset's own provenance (vlalens_record.json, written by record()), when it has one.
    rec = {"datasets": [str(d) for d in datasets],
           "recorded": [json.loads(f.read_text()) if (f := Path(d) / "vlalens_record.json").exists() else None
                        for d in datasets]}
    t_record = time.time() - t0
    state_dim = dss[0].meta.features["observation.state"]["shape"][0]
    privileged = state_dim > 8  # LIBERO's 8-D robot state, then the older recipe's object offsets
    if state_proj not in ("fixed", "trained"):
        raise ValueError(f"state_proj={state_proj!r} is invalid: expected 'fixed' or 'trained'")
    policy_overrides = {"train_state_proj": state_proj == "trained"}
    held = [[k.removeprefix("observation.images.") for k in ds.meta.features if k.startswith("observation.images.")]
            for ds in dss]
    cameras = held[0]
    if any(h != cameras for h in held):
        raise ValueError(f"datasets={[str(d) for d in datasets]!r} is invalid: their cameras differ ({held}); "
                         "expected the same cameras in all")
    if cameras != ["image"]:  # the agent view alone is the default; a second camera goes through the same tower
        policy_overrides["cameras"] = cameras
    policy = build_policy(state_dim=state_dim, seed=seed, **policy_overrides)
    # A warm start keeps its init's normalisation: new datasets would otherwise shift the state token the
    # expert has learnt to read and the action scale it has learnt to predict.
    stats = init_stats(Path(init)) if init is not None else dataset_stats(dss)
    vision_report = None
    if vision is not None:
        bar = tqdm(total=vision.steps, desc="training vision tower")

        def log_vision(step, out):
            bar.update(1)
            if step % 20 == 0:
                bar.set_postfix(loss=f"{out['loss']:.3f}", bce=f"{out['bce']:.3f}")

        vision_report = vision_phase(policy, dss, work, vision, log=log_vision)
        if vision_report.get("resumed"):
            bar.set_description(f"vision tower: resumed from {work}")
        bar.close()
    t_vision = time.time() - t0 - t_record
    init_report = None
    if init is not None:  # checked before the cache phase: a refused init costs no caching
        init_report = {**warm_start(policy, Path(init), {
            "seed": seed, "state_dim": state_dim, "vision": vision_report["recipe"] if vision_report else None}),
            "stats": "the init's"}
    pre, _ = make_pre_post_processors(policy.config, dataset_stats=stats)
    key = {"frame_stride": frame_stride, "seed": seed, "state_dim": state_dim,
           "vision": vision_report["weights_sha256"] if vision_report else "random, frozen",
           "state_stats": {s: v.tolist() for s, v in stats["observation.state"].items()}}
    to_cache = dss if wanted is None else [ds for ds, d in zip(dss, datasets) if Path(d).resolve() in wanted]
    if not to_cache:  # cache_only named none: the vision tower only
        return {"cached_frames": 0, "dataset_frames": 0, "work": str(work)}
    cache, targets, pad, n_frames = prefix_phase(policy, pre, to_cache, stats["action"], frame_stride, work, key)
    if steps == 0:  # the phases up to the cache only (e.g. one process per dataset): nothing to export
        return {"cached_frames": len(targets), "dataset_frames": n_frames, "work": str(work)}
    t_cache = time.time() - t0 - t_record - t_vision
    bar = tqdm(total=steps, desc="training expert")
    log_path = work / "loss.csv"
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with open(log_path, "w") as f:
        f.write("step,loss\n")

        def log(step, loss):
            f.write(f"{step},{loss:.5f}\n")
            bar.update(1)
            if step % 20 == 0:
                bar.set_postfix(loss=f"{loss:.4f}")

        # A warm start draws batches of its own: the first run's seed would replay its batch order.
        data_seed = seed + (init_report["steps_before"] if init_report else 0)
        states = (frame_states(to_cache, stats["observation.state"], frame_stride, policy.config.max_state_dim)
                  if policy.config.train_state_proj else None)
        losses = train_expert(policy, cache, targets, pad, steps, batch=batch, seed=data_seed, log=log, fused=fused,
                              states=states)
    bar.close()
    t_train = time.time() - t0 - t_record - t_vision - t_cache
    meta = {"suite": suite, "task": task, "state_dim": state_dim, "policy": policy_overrides,
            "state_keys": ["observation.state", "observation.environment_state"] if privileged else ["observation.state"],
            "environment_state": list(LiberoSim.ENVIRONMENT_STATE) if privileged else [],
            "vision": vision_report or "random, frozen",
            "recipe": {"episodes": sum(d.meta.total_episodes for d in dss), "steps": steps, "batch": batch,
                       "seed": seed, "data_seed": data_seed, "image_stride": image_stride, "frame_stride": frame_stride,
                       "attention": "fused" if fused else "eager",
                       "train_frames": len(targets), "dataset_frames": n_frames},
            "record": rec, "init": init_report, "loss_first50": float(np.mean(losses[:50])), "loss_last50": float(np.mean(losses[-50:])),
            "minutes": {"record": t_record / 60, "vision": t_vision / 60, "cache": t_cache / 60, "train": t_train / 60}}
    export(policy, stats, meta, Path(out_dir))
    return meta
