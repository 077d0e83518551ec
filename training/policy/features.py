"""Observation features: the newest state plus a velocity proxy, both standardised.

For an observation history ``o_{t-H+1} .. o_t`` (``H = obs_horizon``, raw D4RL states) the
feature vector is

    [ n_x(o_t),  n_v(o_t - o_{t-1}),  ...,  n_v(o_{t-H+2} - o_{t-H+1}) ]      (H * obs_dim values)

with ``n_x`` / ``n_v`` per-dimension standardisers fitted on the training states and on
their one-step differences. The state alone says where the arm is; the difference says
where it is going (the env's observation has no velocities), which is what tells a
chunk apart near a contact. Both heads and the skill transformer read these features.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from training.policy.normalizer import StandardNormalizer

# A one-step difference below this (rad or m per 80 ms) is stillness, not signal.
MIN_VELOCITY_STD = 1e-3


def state_differences(states: list[np.ndarray]) -> np.ndarray:
    """One-step differences within each episode (the first step of an episode has none)."""
    diffs = [np.diff(s, axis=0) for s in states if len(s) > 1]
    return np.concatenate(diffs) if diffs else np.zeros((0, states[0].shape[1]), dtype=np.float32)


class ObservationFeatures(nn.Module):
    def __init__(self, obs_dim: int, obs_horizon: int) -> None:
        super().__init__()
        self.obs_dim, self.obs_horizon = obs_dim, obs_horizon
        self.state = StandardNormalizer(obs_dim)
        self.velocity = StandardNormalizer(obs_dim, min_std=MIN_VELOCITY_STD)

    @property
    def dim(self) -> int:
        return self.obs_dim * self.obs_horizon

    def fit(self, states: list[np.ndarray]) -> ObservationFeatures:
        """Fit both standardisers on the training episodes' states ``[T, obs_dim]`` each."""
        self.state.fit(np.concatenate(states))
        if self.obs_horizon > 1:
            self.velocity.fit(state_differences(states))
        return self

    def robot_columns(self, robot_dims: int) -> list[int]:
        """Columns of the feature vector that describe the robot (its joints in every block)."""
        return [block * self.obs_dim + i for block in range(self.obs_horizon) for i in range(robot_dims)]

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs [B, obs_horizon, obs_dim]`` (oldest first) -> features ``[B, obs_horizon * obs_dim]``."""
        parts = [self.state.normalize(obs[:, -1])]
        if self.obs_horizon > 1:
            diffs = obs[:, 1:] - obs[:, :-1]  # [B, H-1, O], newest last
            parts.append(self.velocity.normalize(diffs.flip(1)).flatten(1))
        return torch.cat(parts, dim=-1)
