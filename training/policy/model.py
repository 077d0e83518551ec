"""The prompt-conditioned policy: skill alignment transformer + conditional diffusion head.

Training (one batch, every mode):

    z_hat   = SAT(o, snapshot(prompt))                 prompt: the row's source (robot video, or
                                                       the imagined / paired demo), in turn
    L_skill = mean || z_hat - z_t ||^2                 z_t: the robot's own embedding at t
    L_diff  = || eps - eps_theta(a_t^k, k | o, z_t) ||^2   (true z_t at train time)
    L       = L_diff + skill_weight * L_skill

Inference: ``z_hat = SAT(o, snapshot(prompt))``, then denoise 16 actions conditioned on
``(o, z_hat)`` and execute the first ``action_horizon``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from training.policy.alignment import SkillAlignmentTransformer
from training.policy.config import PolicyConfig
from training.policy.diffusion import NoiseSchedule
from training.policy.normalizer import RangeNormalizer
from training.policy.unet import ConditionalUnet1D


class PromptPolicy(nn.Module):
    def __init__(self, cfg: PolicyConfig) -> None:
        super().__init__()
        self.cfg = cfg
        obs_features = cfg.obs_horizon * cfg.obs_dim
        self.obs_norm = RangeNormalizer(cfg.obs_dim)
        self.action_norm = RangeNormalizer(cfg.action_dim)
        self.sat = SkillAlignmentTransformer(
            obs_features,
            cfg.emb_dim,
            cfg.snapshot,
            cfg.sat_width,
            cfg.sat_layers,
            cfg.sat_heads,
            cfg.sat_dropout,
        )
        self.head = ConditionalUnet1D(
            cfg.action_dim,
            obs_features + cfg.emb_dim,
            cfg.unet_dims,
            cfg.unet_kernel,
            cfg.unet_groups,
            cfg.timestep_dim,
        )
        self.schedule = NoiseSchedule(cfg.diffusion_steps)

    def obs_features(self, obs: torch.Tensor) -> torch.Tensor:
        """Raw observation history ``[B, obs_horizon, obs_dim]`` -> normalised, flattened."""
        return self.obs_norm.normalize(obs).flatten(1)

    def predict_skill(self, obs: torch.Tensor, snapshot: torch.Tensor) -> torch.Tensor:
        return self.sat(self.obs_features(obs), snapshot)

    def losses(
        self, obs: torch.Tensor, actions: torch.Tensor, skill: torch.Tensor, snapshot: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """``obs [B, Ho, O]``, ``actions [B, Hp, A]`` (raw), ``skill [B, D]``, ``snapshot [B, S, D]``."""
        feats = self.obs_features(obs)
        skill_loss = F.mse_loss(self.sat(feats, snapshot), skill, reduction="none").sum(-1).mean()
        x0 = self.action_norm.normalize(actions)
        noise = torch.randn_like(x0)
        k = torch.randint(0, self.schedule.steps, (x0.shape[0],), device=x0.device)
        eps = self.head(self.schedule.add_noise(x0, noise, k), k, torch.cat([feats, skill], dim=-1))
        diffusion_loss = F.mse_loss(eps, noise)
        total = diffusion_loss + self.cfg.skill_weight * skill_loss
        return {"loss": total, "diffusion": diffusion_loss, "skill": skill_loss}

    @torch.no_grad()
    def act(
        self,
        obs: torch.Tensor,
        snapshot: torch.Tensor,
        generator: torch.Generator | None = None,
        inference_steps: int | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(actions [B, pred_horizon, A] raw, z_hat [B, D])`` for observation histories and snapshots."""
        feats = self.obs_features(obs)
        z_hat = self.sat(feats, snapshot)
        cond = torch.cat([feats, z_hat], dim=-1)
        shape = (obs.shape[0], self.cfg.pred_horizon, self.cfg.action_dim)
        x = self.schedule.sample(
            lambda a, k: self.head(a, k, cond),
            shape,
            inference_steps or self.cfg.inference_steps,
            generator=generator,
            device=obs.device,
            method=self.cfg.sampler,
        )
        return self.action_norm.unnormalize(x), z_hat
