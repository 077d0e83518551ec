"""The prompt-conditioned policy: skill alignment transformer (SAT) + an action head.

Training (one batch of ``B`` robot windows, every mode):

    f       = features(o)                              newest state + velocity proxy, standardised
    z_hat   = SAT(f, snapshot(prompt))                 on the first ``sat_rows`` rows; the prompt is
                                                       the row's source (robot video, or the
                                                       imagined / paired demo), in turn
    L_skill = mean || z_hat - z_t ||^2                 z_t: the robot's own embedding at t
    z_c     = sg(z_hat) on the first ``predicted_rows`` rows, else normalize(z_t + noise)
    L_head  = head.loss([f, z_c], standardise(a_{t:t+Hp}))
    L       = L_head + skill_weight * L_skill

The SAT and the head share no parameter and no gradient (``sg``: stop-gradient; the
features have no parameters), so the sum is two independent optimisations in one
backward pass: the SAT keeps the paper's objective, and it costs only its ``sat_rows``
rows, not the whole batch. The head, which the paper trains on the true ``z_t`` alone,
also sees the SAT's predictions and perturbed ``z_t``: at test time it acts on ``z_hat``.

Inference: ``z_hat = SAT(f, snapshot(prompt))``, then the head's chunk for ``[f, z_hat]``;
``act_with_skill`` takes a skill directly (the evaluation's true-skill rollouts).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from training.policy.config import ROBOT_DIMS, PolicyConfig
from training.policy.features import ObservationFeatures
from training.policy.heads import make_head
from training.policy.normalizer import StandardNormalizer
from training.policy.skill_transformer import SkillAlignmentTransformer


def perturb_skill(z: torch.Tensor, scale: float) -> torch.Tensor:
    """``normalize(z + scale * g / sqrt(D))``, ``g ~ N(0, I)``: a unit skill about ``scale`` away."""
    if scale <= 0:
        return z
    return F.normalize(z + scale * torch.randn_like(z) / z.shape[-1] ** 0.5, dim=-1)


class PromptPolicy(nn.Module):
    def __init__(self, cfg: PolicyConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.features = ObservationFeatures(cfg.obs_dim, cfg.obs_horizon)
        self.action_norm = StandardNormalizer(cfg.action_dim, min_std=1e-3)
        self.sat = SkillAlignmentTransformer(
            self.features.dim,
            cfg.emb_dim,
            cfg.snapshot,
            cfg.sat_width,
            cfg.sat_layers,
            cfg.sat_heads,
            cfg.sat_dropout,
        )
        columns = (
            self.features.robot_columns(min(ROBOT_DIMS, cfg.obs_dim))
            if cfg.head_features == "robot"
            else None
        )
        self.register_buffer("head_columns", torch.tensor(columns or [], dtype=torch.long), persistent=False)
        head_in = len(columns) if columns else self.features.dim
        self.head = make_head(cfg, head_in + cfg.emb_dim)

    def head_input(self, feats: torch.Tensor, skill: torch.Tensor) -> torch.Tensor:
        """The head's condition: its share of the features, then the skill."""
        if len(self.head_columns):
            feats = feats[:, self.head_columns]
        return torch.cat([feats, skill], dim=-1)

    def predict_skill(self, obs: torch.Tensor, snapshot: torch.Tensor) -> torch.Tensor:
        return self.sat(self.features(obs), snapshot)

    def losses(
        self, obs: torch.Tensor, actions: torch.Tensor, skill: torch.Tensor, snapshot: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """``obs [B, Ho, O]``, ``actions [B, Hp, A]`` (raw), ``skill [B, D]``, ``snapshot [n, S, D]``.

        The snapshots belong to the first ``n = sat_rows`` rows."""
        cfg = self.cfg
        feats = self.features(obs)
        n = len(snapshot)
        z_hat = self.sat(feats[:n], snapshot)
        skill_loss = F.mse_loss(z_hat, skill[:n], reduction="none").sum(-1).mean()
        k = cfg.predicted_rows
        cond_skill = torch.cat([z_hat[:k].detach(), perturb_skill(skill[k:], cfg.skill_noise)])
        head_loss = self.head.loss(self.head_input(feats, cond_skill), self.action_norm.normalize(actions))
        total = head_loss + cfg.skill_weight * skill_loss
        return {"loss": total, "head": head_loss, "skill": skill_loss}

    def _chunk(
        self,
        feats: torch.Tensor,
        skill: torch.Tensor,
        generator: torch.Generator | None,
        inference_steps: int | None,
    ) -> torch.Tensor:
        clip = (self.action_norm.lo, self.action_norm.hi)
        x = self.head.sample(self.head_input(feats, skill), generator, inference_steps, clip)
        return self.action_norm.unnormalize(x)

    @torch.no_grad()
    def act(
        self,
        obs: torch.Tensor,
        snapshot: torch.Tensor,
        generator: torch.Generator | None = None,
        inference_steps: int | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(actions [B, pred_horizon, A] raw, z_hat [B, D])`` for observation histories and snapshots."""
        feats = self.features(obs)
        z_hat = self.sat(feats, snapshot)
        return self._chunk(feats, z_hat, generator, inference_steps), z_hat

    @torch.no_grad()
    def act_with_skill(
        self,
        obs: torch.Tensor,
        skill: torch.Tensor,
        generator: torch.Generator | None = None,
        inference_steps: int | None = None,
    ) -> torch.Tensor:
        """Actions ``[B, pred_horizon, A]`` for a given skill ``[B, D]`` (no prompt, no SAT)."""
        return self._chunk(self.features(obs), skill, generator, inference_steps)
