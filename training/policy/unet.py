"""Conditional 1-D U-Net over action sequences (FiLM conditioning), as in Diffusion Policy.

Input ``[B, horizon, action_dim]`` noisy actions, a diffusion timestep and a global
condition vector; output the predicted noise, same shape. Each residual block applies
``scale * h + bias`` from the condition (timestep embedding ++ global condition).
"""

from __future__ import annotations

import math

import torch
from torch import nn


class SinusoidalEmbedding(nn.Module):
    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freqs = torch.exp(-math.log(10_000) * torch.arange(half, device=t.device) / max(half - 1, 1))
        angles = t.float()[:, None] * freqs[None]
        return torch.cat([angles.sin(), angles.cos()], dim=-1)


def _conv_block(c_in: int, c_out: int, kernel: int, groups: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv1d(c_in, c_out, kernel, padding=kernel // 2),
        nn.GroupNorm(min(groups, c_out), c_out),
        nn.Mish(),
    )


class ResidualFiLMBlock(nn.Module):
    def __init__(self, c_in: int, c_out: int, cond_dim: int, kernel: int, groups: int) -> None:
        super().__init__()
        self.conv1 = _conv_block(c_in, c_out, kernel, groups)
        self.conv2 = _conv_block(c_out, c_out, kernel, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * c_out))
        self.skip = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        h = self.conv1(x)
        scale, bias = self.film(cond).unsqueeze(-1).chunk(2, dim=1)
        h = self.conv2(scale * h + bias)
        return h + self.skip(x)


class ConditionalUnet1D(nn.Module):
    def __init__(
        self,
        action_dim: int,
        cond_dim: int,
        dims: tuple[int, ...] = (64, 128, 256),
        kernel: int = 5,
        groups: int = 8,
        timestep_dim: int = 64,
    ) -> None:
        super().__init__()
        self.time_embed = nn.Sequential(
            SinusoidalEmbedding(timestep_dim),
            nn.Linear(timestep_dim, 4 * timestep_dim),
            nn.Mish(),
            nn.Linear(4 * timestep_dim, timestep_dim),
        )
        cdim = timestep_dim + cond_dim
        channels = (action_dim, *dims)
        self.down = nn.ModuleList()
        for i, (c_in, c_out) in enumerate(zip(channels[:-1], channels[1:], strict=True)):
            last = i == len(dims) - 1
            self.down.append(
                nn.ModuleList(
                    [
                        ResidualFiLMBlock(c_in, c_out, cdim, kernel, groups),
                        ResidualFiLMBlock(c_out, c_out, cdim, kernel, groups),
                        nn.Conv1d(c_out, c_out, 3, stride=2, padding=1) if not last else nn.Identity(),
                    ]
                )
            )
        mid = dims[-1]
        self.mid = nn.ModuleList(
            [
                ResidualFiLMBlock(mid, mid, cdim, kernel, groups),
                ResidualFiLMBlock(mid, mid, cdim, kernel, groups),
            ]
        )
        self.up = nn.ModuleList()
        # Every up level doubles the length back; the finest skip is not re-used (as in Diffusion Policy).
        for c_out, c_in in zip(dims[:-1][::-1], dims[1:][::-1], strict=True):
            self.up.append(
                nn.ModuleList(
                    [
                        ResidualFiLMBlock(2 * c_in, c_out, cdim, kernel, groups),
                        ResidualFiLMBlock(c_out, c_out, cdim, kernel, groups),
                        nn.ConvTranspose1d(c_out, c_out, 4, stride=2, padding=1),
                    ]
                )
            )
        self.head = nn.Sequential(
            _conv_block(dims[0], dims[0], kernel, groups), nn.Conv1d(dims[0], action_dim, 1)
        )

    def forward(self, x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """``x [B, H, A]``, ``t [B]``, ``cond [B, C]`` -> ``[B, H, A]``."""
        c = torch.cat([self.time_embed(t), cond], dim=-1)
        h = x.transpose(1, 2)
        skips = []
        for block1, block2, downsample in self.down:
            h = block2(block1(h, c), c)
            skips.append(h)
            h = downsample(h)
        for block in self.mid:
            h = block(h, c)
        for block1, block2, upsample in self.up:
            h = torch.cat([h, skips.pop()], dim=1)
            h = upsample(block2(block1(h, c), c))
        return self.head(h).transpose(1, 2)
