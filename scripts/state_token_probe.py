"""How well can the action expert read the robot state from the VLM prefix? The state enters SmolVLA as one
prefix token (the state projection of the normalised state) that runs through the frozen language model; the
expert reads that token's K/V at every layer. This decodes the state back from each layer's K/V with ridge
regression (scikit-learn, held-out RMSE in normalised units) for states drawn uniformly in [-2, 2]^8 on one
fixed image and instruction.

    .venv/bin/python scripts/state_token_probe.py                        # the random state projection, frozen
    .venv/bin/python scripts/state_token_probe.py --model DIR            # DIR's (a `train-embedded --out` dir)

About 8 min on one core (2,000 prefix passes; AMD EPYC, 2026-12-25).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=None, help="a `vlalens train-embedded --out` dir whose state projection to probe")
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.frames < 100:
        raise SystemExit(f"--frames {args.frames} is invalid: expected at least 100 (a fifth are held out)")

    from safetensors.torch import load_file
    from sklearn.linear_model import RidgeCV

    from core.models.embedded.build import build_policy
    from core.models.hooks import last_token_index
    from core.training.cache import prefix_kv

    torch.set_num_threads(1)
    meta = json.loads((Path(args.model) / "meta.json").read_text()) if args.model else {}
    policy = build_policy(state_dim=meta.get("state_dim", 8), seed=meta.get("recipe", {}).get("seed", 0),
                          **meta.get("policy", {"train_state_proj": False}))
    if args.model:
        shipped = load_file(str(Path(args.model) / "expert.safetensors"))
        policy.load_state_dict({k: v.float() for k, v in shipped.items() if "state_proj" in k}, strict=False)
    dim = policy.config.input_features["observation.state"].shape[0]
    rng = np.random.default_rng(args.seed)
    states = rng.uniform(-2, 2, size=(args.frames, dim)).astype(np.float32)
    image = torch.rand(1, 3, 128, 128, generator=torch.Generator().manual_seed(args.seed))
    tok = policy.model.vlm_with_expert.processor.tokenizer
    text = tok(["pick up the milk and place it in the basket\n"], padding="max_length",
               max_length=policy.config.tokenizer_max_length, return_tensors="pt")
    feats = {}
    with torch.no_grad():
        for s in range(0, args.frames, 50):
            st = torch.as_tensor(states[s:s + 50])
            kv, pad = prefix_kv(policy, {**{k: image.expand(len(st), -1, -1, -1) for k in policy.config.image_features},
                                         "observation.state": st,
                                         "observation.language.tokens": text["input_ids"].expand(len(st), -1),
                                         "observation.language.attention_mask":
                                             text["attention_mask"].bool().expand(len(st), -1)})
            slot = last_token_index(pad)  # the state token: the last real prefix token
            rows = torch.arange(len(st))
            for layer, d in kv.items():
                feats.setdefault(layer, []).append(
                    torch.cat([d["key_states"][rows, slot].flatten(1), d["value_states"][rows, slot].flatten(1)], 1).numpy())
    train = slice(0, args.frames * 4 // 5)
    test = slice(args.frames * 4 // 5, None)
    print(f"state projection: {'of ' + args.model if args.model else 'random, frozen'}; held-out RMSE of the "
          f"state decoded from the state token's K/V (normalised units; the states' own std 1.15)")
    for layer in sorted(feats):
        x = np.concatenate(feats[layer])
        fit = RidgeCV(alphas=np.logspace(-6, 2, 9)).fit(x[train], states[train])
        err = np.sqrt(((fit.predict(x[test]) - states[test]) ** 2).mean(0))
        print(f"layer {layer:2d}: mean {err.mean():.3f}  per dimension {[round(float(e), 3) for e in err]}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
