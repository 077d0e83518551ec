"""Per-dimension standardisation fitted on the training data and saved with the policy.

Why not min-max to [-1, 1]: the kitchen's joints sweep 1.5-4.1 rad over a dataset, so a
0.02 rad precision (what the contacts need) would be 0.01-0.03 units of the scaled range,
far below what a network resolves with a loss summed over 144 outputs. Standardising
puts the typical motion, not the extreme reach, at unit scale.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


class StandardNormalizer(nn.Module):
    """``x -> (x - mean) / std`` per dimension; the statistics live in buffers (saved in state_dict).

    ``std`` is floored at ``min_std``: a dimension that barely moves (a closed door's hinge,
    a finger that is never used) is centred but not stretched, so tiny numerical jitter in
    it cannot become a large input. ``lo`` / ``hi`` are the extremes of the *normalised*
    training data, the box a sampler may clip its outputs to.
    """

    def __init__(self, dim: int, min_std: float = 1e-2) -> None:
        super().__init__()
        self.min_std = min_std
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))
        self.register_buffer("lo", torch.full((dim,), -1.0))
        self.register_buffer("hi", torch.full((dim,), 1.0))

    @torch.no_grad()
    def fit(self, data: np.ndarray) -> StandardNormalizer:
        data = np.asarray(data, dtype=np.float64).reshape(-1, self.mean.numel())
        if len(data) == 0:
            raise ValueError("cannot fit a normaliser on no data")
        mean, std = data.mean(axis=0), np.maximum(data.std(axis=0), self.min_std)
        z = (data - mean) / std
        for name, value in (("mean", mean), ("std", std), ("lo", z.min(axis=0)), ("hi", z.max(axis=0))):
            getattr(self, name).copy_(torch.as_tensor(value, dtype=torch.float32))
        return self

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std

    def unnormalize(self, y: torch.Tensor) -> torch.Tensor:
        return y * self.std + self.mean
