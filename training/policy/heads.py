"""Action heads: condition ``c = [observation features, skill z]`` -> a chunk of normalised actions.

Both heads answer the same two calls, so the policy, its runner, the server and the
evaluation never ask which one they hold:

* ``loss(cond [B, C], x0 [B, Hp, A]) -> scalar`` on standardised actions ``x0``;
* ``sample(cond [B, C], generator, inference_steps) -> [B, Hp, A]`` standardised actions.

``chunk`` (the ``tiny`` / ``small`` default) regresses the whole chunk in one MLP pass with
an L1 loss, ``a_hat = MLP(c)``, ``L = mean |a_hat - x0|``. It is deterministic: it predicts
the conditional median chunk, so where the data hold two ways to act (go left or right
round an obstacle) it averages them, which a diffusion head would not. In this kitchen the
expert's actions are a function of the state and the task, so that costs little, and on two
CPU cores it reaches the ~0.02 rad the contacts need where a diffusion head trained for the
same minutes does not (docs/BENCHMARKS.md, "Policy heads"). It is a compute concession.

``diffusion`` (the paper's, and the ``paper`` preset) is the conditional 1-D U-Net of
Diffusion Policy trained with epsilon prediction, ``L = || eps - eps_theta(x_k, k | c) ||^2``,
and sampled by ``NoiseSchedule`` (see ``diffusion.py``), clipped to the box the training
actions span.
"""

from __future__ import annotations

from typing import Protocol

import torch
import torch.nn.functional as F
from torch import nn

from training.policy.config import PolicyConfig
from training.policy.diffusion import NoiseSchedule
from training.policy.unet import ConditionalUnet1D


class ActionHead(Protocol):
    def loss(self, cond: torch.Tensor, x0: torch.Tensor) -> torch.Tensor: ...

    def sample(
        self,
        cond: torch.Tensor,
        generator: torch.Generator | None = None,
        inference_steps: int | None = None,
        clip: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> torch.Tensor: ...


class ChunkHead(nn.Module):
    """``MLP(c) -> [Hp, A]``: Linear-LayerNorm-GELU blocks, then a linear read-out."""

    def __init__(self, cond_dim: int, horizon: int, action_dim: int, width: int, layers: int) -> None:
        super().__init__()
        self.horizon, self.action_dim = horizon, action_dim
        blocks: list[nn.Module] = []
        d = cond_dim
        for _ in range(layers):
            blocks += [nn.Linear(d, width), nn.LayerNorm(width), nn.GELU()]
            d = width
        self.body = nn.Sequential(*blocks)
        self.out = nn.Linear(d, horizon * action_dim)

    def forward(self, cond: torch.Tensor) -> torch.Tensor:
        return self.out(self.body(cond)).view(-1, self.horizon, self.action_dim)

    def loss(self, cond: torch.Tensor, x0: torch.Tensor) -> torch.Tensor:
        return F.l1_loss(self(cond), x0)

    def sample(self, cond, generator=None, inference_steps=None, clip=None) -> torch.Tensor:
        return self(cond)  # deterministic: generator and steps do not apply


class DiffusionHead(nn.Module):
    """Epsilon-prediction DDPM over the chunk with a FiLM-conditioned 1-D U-Net."""

    def __init__(self, cfg: PolicyConfig, cond_dim: int) -> None:
        super().__init__()
        self.cfg = cfg
        self.net = ConditionalUnet1D(
            cfg.action_dim, cond_dim, cfg.unet_dims, cfg.unet_kernel, cfg.unet_groups, cfg.timestep_dim
        )
        self.schedule = NoiseSchedule(cfg.diffusion_steps)

    def loss(self, cond: torch.Tensor, x0: torch.Tensor) -> torch.Tensor:
        noise = torch.randn_like(x0)
        k = torch.randint(0, self.schedule.steps, (x0.shape[0],), device=x0.device)
        return F.mse_loss(self.net(self.schedule.add_noise(x0, noise, k), k, cond), noise)

    def sample(self, cond, generator=None, inference_steps=None, clip=None) -> torch.Tensor:
        return self.schedule.sample(
            lambda a, k: self.net(a, k, cond),
            (cond.shape[0], self.cfg.pred_horizon, self.cfg.action_dim),
            inference_steps or self.cfg.inference_steps,
            generator=generator,
            device=cond.device,
            method=self.cfg.sampler,
            clip=clip if clip is not None else (-1.0, 1.0),
        )


def make_head(cfg: PolicyConfig, cond_dim: int) -> ChunkHead | DiffusionHead:
    if cfg.head == "chunk":
        return ChunkHead(cond_dim, cfg.pred_horizon, cfg.action_dim, cfg.mlp_width, cfg.mlp_layers)
    return DiffusionHead(cfg, cond_dim)
