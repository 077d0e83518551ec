"""Per-dimension min-max scaling to [-1, 1], fitted on the training data and saved with the policy."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

# Dimensions that barely move (a constant object joint) are not stretched: the range is floored.
MIN_RANGE = 1e-2


class RangeNormalizer(nn.Module):
    """``x -> 2 (x - lo) / (hi - lo) - 1``; the statistics live in buffers (saved in state_dict)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("lo", torch.zeros(dim))
        self.register_buffer("hi", torch.ones(dim))

    @torch.no_grad()
    def fit(self, data: np.ndarray) -> RangeNormalizer:
        data = np.asarray(data, dtype=np.float64).reshape(-1, self.lo.numel())
        lo, hi = data.min(axis=0), data.max(axis=0)
        centre, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, MIN_RANGE / 2)
        self.lo.copy_(torch.as_tensor(centre - half, dtype=torch.float32))
        self.hi.copy_(torch.as_tensor(centre + half, dtype=torch.float32))
        return self

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        return 2 * (x - self.lo) / (self.hi - self.lo) - 1

    def unnormalize(self, y: torch.Tensor) -> torch.Tensor:
        return (y + 1) / 2 * (self.hi - self.lo) + self.lo
