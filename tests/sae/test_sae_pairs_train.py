import numpy as np
import pandas as pd
import torch

from core.sae.pairs import frame_pairs, pair_latents, prompt_pairs
from core.sae.train import evaluate, train_topk


def test_prompt_pairs_differ_only_in_target():
    pairs = prompt_pairs("open_close", n=8)
    assert len(pairs) == 8
    for p, q in pairs:
        assert p != q and len(set(p.split()) ^ set(q.split())) <= 4
    own = prompt_pairs("open_close", n=5, bases=["pick up the soup", "put the mug on the plate"])
    assert own[0] == ("open the gripper and pick up the soup", "close the gripper and pick up the soup")
    assert "put the mug on the plate" in own[1][0]
    assert own[4] == own[0]  # templates (4) and bases (2) both cycle


def test_frame_pairs_from_step_table():
    # Two rollouts; gripper cmd -1 open / +1 closed; flips at steps 3 (close) and 6 (open) in r0.
    cmd = [-1, -1, -1, 1, 1, 1, -1, -1] + [1, 1, -1, -1, 1]
    rid = [0] * 8 + [1] * 5
    table = pd.DataFrame(dict(rollout_id=rid, step=list(range(8)) + list(range(5)), gripper_cmd=cmd))
    pairs = frame_pairs(table)
    assert pairs == [(5, 2), (9, 11)]  # (row before opening, row before closing), per rollout
    z = np.arange(13 * 3, dtype=np.float32).reshape(13, 3)
    zp, zn = pair_latents(z, pairs)
    assert torch.equal(zp[0], torch.tensor(z[5])) and torch.equal(zn[1], torch.tensor(z[11]))


def test_train_topk_on_sparse_data():
    g = torch.Generator().manual_seed(0)
    dirs = torch.randn(64, 16, generator=g)
    codes = torch.rand(6000, 64, generator=g) * (torch.rand(6000, 64, generator=g) < 0.06)
    acts = codes @ dirs
    sae, stats = train_topk(acts[:5000], d_sae=128, k=8, total_samples=40_000, batch=256, lr=3e-3, hook_name="vlm.L0.resid_post")
    m = evaluate(sae, acts[5000:])
    assert m["explained_variance"] > 0.8, m
    assert m["l0"] <= 8 + 1e-6 and 0 <= m["dead_fraction"] < 1
    assert sae.cfg.metadata.hook_name == "vlm.L0.resid_post" and stats["steps"] == -(-40_000 // 256)
