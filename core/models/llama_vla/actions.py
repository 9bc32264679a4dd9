"""Action tokens <-> 7-D actions, as OpenVLA does it (prismatic/vla/action_tokenizer.py and
`predict_action`'s un-normalisation); Magma's robot actions use the same scheme.

Each action dimension is one token among the last `n_bins` ids below `vocab_size`. Token t is bin
`vocab_size - t`; the bins are `np.linspace(-1, 1, n_bins)` and a token decodes to the centre of its
bin (OpenVLA's 256 bin edges give 255 centres: the lowest action token id decodes like the next one).
The normalised value a in [-1, 1] becomes `0.5 (a + 1) (high - low) + low` where `mask` is set
(OpenVLA's per-dataset q01/q99 statistics; its gripper dimension is unmasked and stays in [-1, 1]).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

GRIPPER = ("raw", "openvla_libero")


@dataclass(frozen=True)
class ActionBins:
    vocab_size: int  # OpenVLA counts from the tokenizer's vocab size (may be below the LM head's rows)
    low: tuple[float, ...]  # per dimension: q01 of the training actions
    high: tuple[float, ...]  # q99
    mask: tuple[bool, ...]  # which dimensions are un-normalised
    n_bins: int = 256
    # "openvla_libero": OpenVLA's LIBERO eval turns a [0, 1] gripper output into -1 open / +1 close
    # (normalize_gripper_action with binarize, then invert_gripper_action).
    gripper: str = "raw"

    def __post_init__(self):
        n = len(self.low)
        if not n or len(self.high) != n or len(self.mask) != n:
            raise ValueError(f"action bins: low, high and mask need one entry per dimension, got "
                             f"{len(self.low)}, {len(self.high)}, {len(self.mask)}")
        if not 2 <= self.n_bins <= self.vocab_size:
            raise ValueError(f"action bins: n_bins={self.n_bins} must be in 2..vocab_size={self.vocab_size}")
        if self.gripper not in GRIPPER:
            raise ValueError(f"action bins: gripper={self.gripper!r}: expected one of {GRIPPER}")

    @classmethod
    def uniform(cls, vocab_size: int, action_dim: int = 7, scale: float = 1.0, **kw) -> "ActionBins":
        """Stats of ±scale on every dimension but the gripper (the last), which stays in [-1, 1]."""
        return cls(vocab_size, (-scale,) * (action_dim - 1) + (-1.0,), (scale,) * (action_dim - 1) + (1.0,),
                   (True,) * (action_dim - 1) + (False,), **kw)

    @property
    def action_dim(self) -> int:
        return len(self.low)

    @property
    def token_range(self) -> tuple[int, int]:
        """[first, end) of the action token ids."""
        return self.vocab_size - self.n_bins, self.vocab_size

    def _centres(self) -> np.ndarray:
        edges = np.linspace(-1.0, 1.0, self.n_bins)
        return (edges[:-1] + edges[1:]) / 2.0

    def normalized(self, token_ids) -> np.ndarray:
        """Token ids -> bin centres in [-1, 1] (OpenVLA's decode_token_ids_to_actions)."""
        d = self.vocab_size - np.asarray(token_ids, dtype=np.int64)
        return self._centres()[np.clip(d - 1, 0, self.n_bins - 2)]

    def tokens(self, normalized) -> np.ndarray:
        """Normalised actions in [-1, 1] -> token ids (OpenVLA's ActionTokenizer.__call__)."""
        a = np.clip(np.asarray(normalized, dtype=np.float64), -1.0, 1.0)
        return self.vocab_size - np.digitize(a, np.linspace(-1.0, 1.0, self.n_bins))

    def decode(self, token_ids) -> np.ndarray:
        """Token ids [..., action_dim] -> actions in the simulator's units (float64)."""
        a = self.normalized(token_ids)
        lo, hi, m = np.asarray(self.low), np.asarray(self.high), np.asarray(self.mask, dtype=bool)
        out = np.where(m, 0.5 * (a + 1.0) * (hi - lo) + lo, a)
        if self.gripper == "openvla_libero":
            out[..., -1] = -np.sign(2.0 * out[..., -1] - 1.0)
        return out

    def decode_expected(self, normalized):
        """Expected normalised values (a torch tensor [..., action_dim], e.g. softmax-weighted bin centres)
        -> actions in the simulator's units, differentiable: decode's affine map; for gripper
        "openvla_libero" the linear 1 - 2x in place of its -sign(2x - 1)."""
        import torch

        lo, hi = (torch.tensor(v, dtype=normalized.dtype, device=normalized.device) for v in (self.low, self.high))
        m = torch.tensor(self.mask, device=normalized.device)
        out = torch.where(m, 0.5 * (normalized + 1.0) * (hi - lo) + lo, normalized)
        if self.gripper == "openvla_libero":
            out = torch.cat([out[..., :-1], 1.0 - 2.0 * out[..., -1:]], -1)
        return out

    def to_json(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_json(cls, d: dict) -> "ActionBins":
        return cls(int(d["vocab_size"]), tuple(map(float, d["low"])), tuple(map(float, d["high"])),
                   tuple(map(bool, d["mask"])), int(d.get("n_bins", 256)), d.get("gripper", "raw"))
