"""DDPM noise schedule with DDPM and DDIM samplers (epsilon prediction, clipped samples).

Forward process: ``x_t = sqrt(abar_t) x_0 + sqrt(1 - abar_t) eps`` with the
``squaredcos_cap_v2`` schedule ``abar(t) = cos^2(((t/T) + s) / (1 + s) * pi / 2)``, s = 0.008,
betas capped at 0.999. The network predicts ``eps``; both samplers visit a descending
sub-sequence ``t_1 > t_2 > ... `` of the training timesteps (all of them for plain DDPM),
rebuild ``x_0 = (x_t - sqrt(1 - abar_t) eps) / sqrt(abar_t)``, clip it to the box the
training actions span (per dimension, in normalised units; [-1, 1] by default) and step to
the next visited timestep ``s``:

* ``ddpm`` (ancestral): draw from the posterior ``q(x_s | x_t, x_0)`` of the respaced chain,
  ``beta = 1 - abar_t / abar_s``, mean ``(sqrt(abar_s) beta x_0 + sqrt(1 - beta) (1 - abar_s)
  x_t) / (1 - abar_t)``, variance ``beta (1 - abar_s) / (1 - abar_t)``;
* ``ddim`` (eta = 0): ``x_s = sqrt(abar_s) x_0 + sqrt(1 - abar_s) eps``, deterministic.

Measured on the small policies (docs/BENCHMARKS.md): ancestral sampling with 10-20 steps is
as close to the data as 60-step DDPM, while DDIM stays far off even with 60 steps, so
``ddpm`` is the default and fewer steps means a shorter ancestral chain.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

SAMPLERS = ("ddpm", "ddim")


def cosine_alpha_bars(steps: int, s: float = 0.008, max_beta: float = 0.999) -> torch.Tensor:
    """``abar_t`` for t = 0..steps-1 of the squaredcos_cap_v2 schedule (float64)."""

    def abar(t: float) -> float:
        return math.cos((t / steps + s) / (1 + s) * math.pi / 2) ** 2

    betas = [min(1 - abar(i + 1) / abar(i), max_beta) for i in range(steps)]
    return torch.cumprod(1 - torch.tensor(betas, dtype=torch.float64), dim=0)


class NoiseSchedule:
    def __init__(self, steps: int) -> None:
        self.steps = steps
        self.alpha_bars = cosine_alpha_bars(steps)

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        abar = self.alpha_bars.to(x0.device)[t].to(x0.dtype).view(-1, *([1] * (x0.dim() - 1)))
        return abar.sqrt() * x0 + (1 - abar).sqrt() * noise

    def timesteps(self, inference_steps: int) -> list[int]:
        """Descending timesteps visited by a sampler with ``inference_steps`` network calls."""
        if inference_steps >= self.steps:
            return list(range(self.steps - 1, -1, -1))
        stride = self.steps / inference_steps
        return sorted({int(round(i * stride)) for i in range(inference_steps)}, reverse=True)

    @torch.no_grad()
    def sample(
        self,
        eps_model: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
        shape: tuple[int, ...],
        inference_steps: int,
        generator: torch.Generator | None = None,
        device: torch.device | str = "cpu",
        method: str = "ddpm",
        clip: tuple[torch.Tensor | float, torch.Tensor | float] = (-1.0, 1.0),
    ) -> torch.Tensor:
        """Denoise pure noise of ``shape`` in ``inference_steps`` network calls (``method``: see above).

        ``clip``: lower and upper bounds of ``x_0`` (scalars, or tensors broadcast over ``shape``)."""
        if method not in SAMPLERS:
            raise ValueError(f"unknown sampler {method!r}; samplers are {list(SAMPLERS)}")
        x = torch.randn(shape, generator=generator, device=device)
        lo, hi = (torch.as_tensor(b, dtype=torch.float64, device=device) for b in clip)
        abars = self.alpha_bars.to(device)
        ts = self.timesteps(inference_steps)
        ddpm = method == "ddpm"
        for i, t in enumerate(ts):
            prev = ts[i + 1] if i + 1 < len(ts) else -1
            abar_t = abars[t]
            abar_prev = abars[prev] if prev >= 0 else torch.ones((), dtype=abars.dtype, device=device)
            eps = eps_model(x, torch.full((shape[0],), t, dtype=torch.long, device=device)).double()
            x0 = torch.maximum(
                torch.minimum((x.double() - (1 - abar_t).sqrt() * eps) / abar_t.sqrt(), hi), lo
            )
            if ddpm:
                beta_t = 1 - abar_t / abar_prev
                mean = (
                    abar_prev.sqrt() * beta_t * x0 + (1 - beta_t).sqrt() * (1 - abar_prev) * x.double()
                ) / (1 - abar_t)
                if prev >= 0:
                    var = beta_t * (1 - abar_prev) / (1 - abar_t)
                    noise = torch.randn(shape, generator=generator, device=device).double()
                    mean = mean + var.clamp(min=1e-20).sqrt() * noise
                x = mean.float()
            else:
                x = (abar_prev.sqrt() * x0 + (1 - abar_prev).sqrt() * eps).float()
        return x
