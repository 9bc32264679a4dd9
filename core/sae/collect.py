"""Collecting residual-stream activations to train SAEs and to read latents.

Two sources:
- the policy itself (`policy_residuals`): `model.run_prefix(obs)` under `run_with_cache` — the true
  distribution, image and state tokens included, but one prefix pass per observation;
- a plain LLaMA-style LM (`lm_residuals`, e.g. SmolLM2-135M) on varied text, batched and cheap.
  The embedded policy's VLM has SmolLM2's weights, but SmolVLA scales language embeddings by
  sqrt(d_model) and lets the prefix attend bidirectionally, so this stream is only a neighbour of
  the policy's: use it as filler, weighted below the policy's own activations.
"""

from __future__ import annotations

import random
from pathlib import Path

import torch

from core.models.hooks import hook_name, last_token_index

OBJECTS = ["black bowl", "plate", "ketchup bottle", "alphabet soup", "cream cheese box", "wine bottle",
           "butter", "mug", "tomato sauce", "orange juice", "milk", "basket", "bbq sauce", "chocolate pudding"]
PLACES = ["on the plate", "in the basket", "on the stove", "on top of the cabinet", "in the top drawer",
          "on the wooden tray", "next to the bowl", "into the microwave", "on the left side of the table"]
VERBS = ["put the {o} {p}", "pick up the {o} and place it {p}", "move the {o} {p}", "place the {o} {p}"]
FIXED = ["open the top drawer of the cabinet", "close the microwave", "turn on the stove",
         "open the gripper", "close the gripper", "open the middle drawer", "close the top drawer",
         "push the plate to the front of the stove", "lift the bowl high", "keep the arm low"]
MANNERS = ["", "quickly ", "slowly ", "fast, ", "slowly and carefully ", "gently ", "carefully ",
           "keep the gripper open and ", "close the gripper and ", "open the gripper, then ",
           "lift high and ", "stay low and ", "move fast: ", "move slowly: ", "hold the arm high while you "]


def instructions(n: int, seed: int = 0) -> list[str]:
    """LIBERO-like task instructions with manner words (fast/slow, open/close, high/low) mixed in."""
    rng = random.Random(seed)
    out = []
    for _ in range(n):
        if rng.random() < 0.25:
            base = rng.choice(FIXED)
        else:
            base = rng.choice(VERBS).format(o=rng.choice(OBJECTS), p=rng.choice(PLACES))
        out.append(rng.choice(MANNERS) + base)
    return out


def generic_text(n: int, seed: int = 0, max_chars: int = 400) -> list[str]:
    """English prose taken from docstrings/docs of installed packages: varied, offline, free."""
    import site

    rng = random.Random(seed)
    roots = [Path(p) for p in site.getsitepackages()]
    files = [f for r in roots for pat in ("*/README*", "*/*.md", "*/*/*.md", "*/*/*.rst") for f in r.glob(pat)]
    rng.shuffle(files)
    chunks: list[str] = []
    for f in files:
        try:
            text = f.read_text(errors="ignore")
        except OSError:
            continue
        paras = [p.strip() for p in text.split("\n\n") if len(p.strip()) > 80 and "```" not in p]
        chunks.extend(p[:max_chars] for p in paras)
        if len(chunks) >= n:
            break
    rng.shuffle(chunks)
    return chunks[:n]


@torch.no_grad()
def lm_residuals(lm, tok, texts: list[str], layer: int, batch: int = 16, max_len: int = 64,
                 where: str = "resid_post") -> torch.Tensor:
    """[N_tokens, d] residuals of a transformers LLaMA-style LM at `layer` (valid tokens only).

    resid_post of layer l = output of decoder layer l (forward hook); resid_pre = its input."""
    layers = lm.model.layers
    got: list[torch.Tensor] = []
    box = {}

    def post(_m, _args, out):
        box["h"] = out[0] if isinstance(out, tuple) else out
        raise _Stop  # later layers are wasted work here

    def pre(_m, args, kwargs):
        box["h"] = args[0] if args else kwargs["hidden_states"]
        raise _Stop

    handle = (layers[layer].register_forward_hook(post) if where == "resid_post"
              else layers[layer].register_forward_pre_hook(pre, with_kwargs=True))
    try:
        for i in range(0, len(texts), batch):
            enc = tok(texts[i:i + batch], return_tensors="pt", padding=True, truncation=True, max_length=max_len)
            try:
                lm.model(input_ids=enc["input_ids"], attention_mask=enc["attention_mask"])
            except _Stop:
                pass
            got.append(box["h"][enc["attention_mask"].bool()].float().cpu())
    finally:
        handle.remove()
    return torch.cat(got)


def last_valid(act: torch.Tensor, pad_mask: torch.Tensor | None) -> torch.Tensor:
    """[B, d] activation at the last valid token of each row of a [B, T, d] prefix activation."""
    if act.ndim == 2:
        return act
    if pad_mask is None:
        return act[:, -1]
    return act[torch.arange(act.shape[0]), last_token_index(pad_mask)]


class _Stop(Exception):
    """Raised by a hook to end a prefix pass once the wanted layer has fired (later layers are waste)."""


def stack_observations(observations: list[dict]) -> dict:
    """A batched LeRobot observation from single ones (tensors stacked, task strings listed)."""
    out = {}
    for key in observations[0]:
        vals = [o[key] for o in observations]
        out[key] = vals if isinstance(vals[0], str) else torch.stack([torch.as_tensor(v) for v in vals])
    return out


@torch.no_grad()
def policy_residuals(model, observations, hook_name: str, pos: str = "all", batch: int = 16,
                     stop_early: bool = True) -> torch.Tensor:
    """[N, d] residuals at `hook_name` of the policy's prefix pass over observations.

    pos='all' keeps every valid prefix token; 'last' one row per observation (as seed A, the SAE
    steering study of a Magma-style VLA, reads its latents).
    Observations go through in batches; with stop_early the pass is cut off right after the hook
    fires (halves the cost at a mid layer)."""
    observations = list(observations)
    rows = []
    box = {}

    def grab(act, ctx):
        box["act"], box["mask"] = act.detach().float().clone(), ctx.pad_mask
        if stop_early:
            raise _Stop

    for i in range(0, len(observations), batch):
        obs = stack_observations(observations[i:i + batch]) if batch > 1 else observations[i]
        box.clear()
        try:
            with model.hooks([(hook_name, grab)]):
                model.run_prefix(obs)
        except _Stop:
            pass
        act, mask = box["act"], box["mask"]
        if act.ndim == 2:
            act = act[None]
        if pos == "last":
            rows.append(last_valid(act, mask))
        else:
            rows.append(act[mask.bool()] if mask is not None else act.reshape(-1, act.shape[-1]))
    return torch.cat(rows).cpu()


def synthetic_image(shape, g: torch.Generator) -> torch.Tensor:
    """A varied stand-in camera image in [0, 1]: smooth colour fields, blobs and some noise."""
    c, h, w = shape
    low = torch.rand(c, 1 + int(torch.randint(1, 8, (1,), generator=g)), 1 + int(torch.randint(1, 8, (1,), generator=g)), generator=g)
    img = torch.nn.functional.interpolate(low[None], size=(h, w), mode="bilinear", align_corners=False)[0]
    noise = float(torch.rand(1, generator=g)) * 0.3
    return (img + noise * torch.randn(shape, generator=g)).clamp(0, 1)


def observations_for(model, texts: list[str], seed: int = 0, varied_images: bool = True) -> list[dict]:
    """One synthetic observation per instruction: the model's example observation (random state),
    with smoother, more varied images than uniform noise when `varied_images`."""
    out = []
    for i, t in enumerate(texts):
        obs = model.example_observation(task=t, seed=seed + i)
        if varied_images:
            g = torch.Generator().manual_seed(10_000 + seed + i)
            for k, v in obs.items():
                if k.startswith("observation.images."):
                    obs[k] = synthetic_image(tuple(v.shape), g)
        out.append(obs)
    return out


def dataset_observations(roots: list, every: int = 4) -> list[dict]:
    """Real observations (rendered LIBERO images, states, instructions with manner words) from
    LeRobotDatasets such as the embedded policy's demonstrations (`vlalens record-demos`): every
    `every`-th frame whose camera image was fresh."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from core.dataset_columns import column

    out = []
    for root in roots:
        ds = LeRobotDataset("vlalens/demos", root=root)
        fresh = (column(ds, "observation.camera_fresh").reshape(-1).astype(bool)
                 if "observation.camera_fresh" in ds.features else None)
        for i in range(0, len(ds), every):
            if fresh is not None and not fresh[i]:
                continue
            item = ds[i]
            state = item["observation.state"]
            obs = {"task": item["task"], "observation.images.image": item["observation.images.image"],
                   "observation.state": state[:8]}
            if state.shape[0] > 8:  # the embedded policy's privileged object positions
                obs["observation.environment_state"] = state[8:]
            out.append(obs)
    return out


def training_set_from_datasets(model, layer: int, roots: list, held_out_roots: list, batch: int = 16,
                               where: str = "resid_post", log=print) -> dict:
    """Train / held-out rows from real recorded observations, split by dataset (so by episode)."""
    import time

    hook = hook_name("vlm", layer, where)
    t0 = time.time()
    train_obs, held_obs = dataset_observations(roots, every=1), dataset_observations(held_out_roots, every=2)
    train = policy_residuals(model, train_obs, hook, batch=batch)
    held = policy_residuals(model, held_obs, hook, batch=batch)
    log(f"[sae] {len(train)} train / {len(held)} held-out rows from {len(train_obs)} + {len(held_obs)} "
        f"recorded observations ({time.time() - t0:.0f} s)")
    return dict(train=train, held_out=held, hook_name=hook, n_obs=len(train_obs), n_held_out=len(held_obs),
                lm_texts=0, seed=0, datasets=[str(r) for r in roots], held_out_datasets=[str(r) for r in held_out_roots])


def training_set(model, layer: int, n_obs: int, n_held_out: int, lm_texts: int = 0, seed: int = 0,
                 batch: int = 16, where: str = "resid_post", log=print) -> dict:
    """Train and held-out residual rows at `vlm.L{layer}.{where}`; split by observation, not by row.

    The policy's own prefix tokens (image, text, state) from synthetic observations with LIBERO-like
    instructions; optionally `lm_texts` generic texts through the plain SmolLM2 as filler (train only:
    the held-out score is on the policy's distribution, the one that gets steered)."""
    import time

    hook = hook_name("vlm", layer, where)
    t0 = time.time()
    train_obs = observations_for(model, instructions(n_obs, seed), seed=seed)
    held_obs = observations_for(model, instructions(n_held_out, seed + 7919), seed=seed + 7919)
    train = [policy_residuals(model, train_obs[i:i + 256], hook, batch=batch) for i in range(0, len(train_obs), 256)]
    log(f"[sae] {sum(len(t) for t in train)} policy rows from {n_obs} observations ({time.time() - t0:.0f} s)")
    held = policy_residuals(model, held_obs, hook, batch=batch)
    if lm_texts:
        from core.models.embedded.smollm2 import load_smollm2

        lm, tok = load_smollm2()
        texts = instructions(lm_texts // 2, seed + 1) + generic_text(lm_texts - lm_texts // 2, seed)
        train.append(lm_residuals(lm, tok, texts, layer, where=where))
        log(f"[sae] + {len(train[-1])} SmolLM2 text rows ({time.time() - t0:.0f} s)")
    return dict(train=torch.cat(train), held_out=held, hook_name=hook, n_obs=n_obs, n_held_out=n_held_out,
                lm_texts=lm_texts, seed=seed)
