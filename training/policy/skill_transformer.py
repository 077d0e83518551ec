"""Skill alignment transformer: (observation, prompt snapshot) -> the skill to execute now.

Tokens: one observation token (the flattened normalised observation history, projected)
followed by the ``snapshot`` prompt embeddings (projected, plus a learned position so the
sorted order of the snapshot carries time). Pre-norm transformer blocks mix them; the
observation token's output, projected to the encoder's space and L2-normalised, is the
predicted skill embedding ``z_hat`` (trained by MSE to the robot's own ``z_t``).

Only the observation token is read out, so the last block computes its query and
feed-forward for that token alone (keys and values still come from every token). The
result is exactly that of a full ``nn.TransformerEncoder`` of pre-norm layers (whose
parameter names the blocks keep), at a fraction of the last layer's cost: with 2 layers
over 101 tokens that is ~40% of the transformer's training time.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class PreNormBlock(nn.Module):
    """``x + MHA(LN(x))`` then ``x + FF(LN(x))``, for the rows of ``x`` selected as queries."""

    def __init__(self, width: int, heads: int, dropout: float) -> None:
        super().__init__()
        self.self_attn = nn.MultiheadAttention(width, heads, dropout=dropout, batch_first=True)
        self.linear1 = nn.Linear(width, 4 * width)
        self.linear2 = nn.Linear(4 * width, width)
        self.norm1 = nn.LayerNorm(width)
        self.norm2 = nn.LayerNorm(width)
        self.dropout = nn.Dropout(dropout)
        self.dropout1 = nn.Dropout(dropout)
        self.dropout2 = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, queries: int | None = None) -> torch.Tensor:
        """``x [B, T, W]`` -> ``[B, queries or T, W]`` (the first ``queries`` tokens)."""
        h = self.norm1(x)
        q = h if queries is None else h[:, :queries]
        out = (x if queries is None else x[:, :queries]) + self.dropout1(
            self.self_attn(q, h, h, need_weights=False)[0]
        )
        ff = self.linear2(self.dropout(F.gelu(self.linear1(self.norm2(out)))))
        return out + self.dropout2(ff)


class _Blocks(nn.Module):
    def __init__(self, width: int, heads: int, layers: int, dropout: float) -> None:
        super().__init__()
        self.layers = nn.ModuleList(PreNormBlock(width, heads, dropout) for _ in range(layers))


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
        self.encoder = _Blocks(width, heads, layers, dropout)
        self.norm = nn.LayerNorm(width)
        self.head = nn.Linear(width, emb_dim)

    def forward(self, obs: torch.Tensor, prompt: torch.Tensor) -> torch.Tensor:
        """``obs [B, F]``, ``prompt [B, S, D]`` -> unit ``z_hat [B, D]``."""
        tokens = torch.cat([self.obs_proj(obs)[:, None], self.prompt_proj(prompt)], dim=1)
        h = tokens + self.position[:, : tokens.shape[1]]
        blocks = self.encoder.layers
        for i, block in enumerate(blocks):
            h = block(h, queries=1 if i == len(blocks) - 1 else None)
        return F.normalize(self.head(self.norm(h[:, 0])), dim=-1)
