"""`vlalens sweep` with the flow-matching start noise fixed at zero instead of drawn: an inference-time check of
whether the noise draw is what costs the grasps (docs/results/objects.md). Not a policy execution the product
offers; its results dir is labelled only by its name, so give it one of its own.
Usage: .venv/bin/python scripts/zero_noise_sweep.py SWEEP.yaml --out runs/zero_noise --workers 0 --model DIR
(--workers 0: the rollouts run in this process, where the patch is)."""

import sys

import torch

from core.models.smolvla import model as smolvla

drawn = smolvla.HookedVLA.select_action


def zero_noise(self, obs, step=None, noise=None):
    if noise is None and self.needs_new_chunk():
        noise = torch.zeros(1, self.policy.config.chunk_size, self.policy.config.max_action_dim)
    return drawn(self, obs, step=step, noise=noise)


if __name__ == "__main__":
    if "--workers" not in sys.argv or sys.argv[sys.argv.index("--workers") + 1] != "0":
        sys.exit("scripts/zero_noise_sweep.py: pass --workers 0 (the patch lives in this process only)")
    smolvla.HookedVLA.select_action = zero_noise
    from core.cli import main

    sys.exit(main(sys.argv[1:]))
