"""Skill alignment transformer: (observation, prompt snapshot) -> the skill to execute now.

Tokens: one observation token (the flattened normalised observation history, projected)
followed by the ``snapshot`` prompt embeddings (projected, plus a learned position so the
sorted order of the snapshot carries time). A pre-norm transformer encoder mixes them; the
observation token's output, projected to the encoder's space and L2-normalised, is the
predicted skill embedding ``z_hat`` (trained by MSE to the robot's own ``z_t``).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class SkillAlignmentTransformer(nn.Module):
    def __init__(
        self,
        obs_features: int,
        emb_dim: int,
        snapshot: int,
        width: int,
        layers: int,
        heads: int,
        dropout: float,
    ) -> None:
        super().__init__()
        self.obs_proj = nn.Linear(obs_features, width)
        self.prompt_proj = nn.Linear(emb_dim, width)
        self.position = nn.Parameter(torch.zeros(1, snapshot + 1, width))
        nn.init.normal_(self.position, std=0.02)
        layer = nn.TransformerEncoderLayer(
            width, heads, 4 * width, dropout=dropout, activation="gelu", batch_first=True, norm_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(width)
        self.head = nn.Linear(width, emb_dim)

    def forward(self, obs: torch.Tensor, prompt: torch.Tensor) -> torch.Tensor:
        """``obs [B, F]``, ``prompt [B, S, D]`` -> unit ``z_hat [B, D]``."""
        tokens = torch.cat([self.obs_proj(obs)[:, None], self.prompt_proj(prompt)], dim=1)
        h = self.encoder(tokens + self.position[:, : tokens.shape[1]])
        return F.normalize(self.head(self.norm(h[:, 0])), dim=-1)
