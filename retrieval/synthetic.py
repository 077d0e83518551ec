"""Structured synthetic embedding sequences for tests and benchmarks.

No trained encoder is needed to build and measure retrieval, but uniform random
vectors would make every distance look alike. Here tasks are regions on the unit
sphere (a random centre each, points scattered around it), a play clip drifts from
a point in one task region to a point in the same or a neighbouring region along a
noisy path, and a robot episode chains several tasks at its own speed, which gives
the mismatched-execution flavour (different timing, different noise) of real
robot/demonstrator pairs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _normalise_rows(x: np.ndarray) -> np.ndarray:
    return (x / np.linalg.norm(x, axis=-1, keepdims=True)).astype(np.float32)


@dataclass(frozen=True)
class SyntheticWorld:
    """Task centres on the unit sphere plus the noise levels used to draw sequences."""

    centres: np.ndarray  # [n_tasks, D], unit rows
    spread: float = 0.6  # scatter of a region's points around its centre (norm of the offset)
    frame_noise: float = 0.15  # per-frame jitter (norm)

    @property
    def dim(self) -> int:
        return int(self.centres.shape[1])

    @property
    def n_tasks(self) -> int:
        return int(self.centres.shape[0])

    def region_point(self, rng: np.random.Generator, task: int) -> np.ndarray:
        offset = rng.standard_normal(self.dim) * (self.spread / np.sqrt(self.dim))
        return self.centres[task] + offset

    def path(self, rng: np.random.Generator, start: np.ndarray, end: np.ndarray, n_frames: int) -> np.ndarray:
        """A drifting path from ``start`` to ``end`` with a random, monotone timing warp."""
        warp = rng.uniform(0.6, 1.6)
        s = np.linspace(0.0, 1.0, n_frames) ** warp
        points = (1.0 - s)[:, None] * start[None, :] + s[:, None] * end[None, :]
        noise = rng.standard_normal((n_frames, self.dim)) * (self.frame_noise / np.sqrt(self.dim))
        return _normalise_rows(points + noise)


def make_world(n_tasks: int = 32, dim: int = 256, seed: int = 0, **noise: float) -> SyntheticWorld:
    rng = np.random.default_rng(seed)
    centres = _normalise_rows(rng.standard_normal((n_tasks, dim)))
    return SyntheticWorld(centres=centres, **noise)


def make_clips(
    world: SyntheticWorld,
    n_clips: int,
    n_frames: int = 30,
    seed: int = 1,
    transition_share: float = 0.3,
) -> tuple[np.ndarray, np.ndarray]:
    """Play clips ``[n_clips, n_frames, D]`` (float32, unit rows) and their task labels.

    A share of the clips drifts into a second task's region (a transition clip); the
    label is the task the clip starts in.
    """
    rng = np.random.default_rng(seed)
    clips = np.empty((n_clips, n_frames, world.dim), dtype=np.float32)
    tasks = rng.integers(0, world.n_tasks, size=n_clips)
    for i, task in enumerate(tasks):
        end_task = int(rng.integers(0, world.n_tasks)) if rng.random() < transition_share else int(task)
        clips[i] = world.path(
            rng, world.region_point(rng, int(task)), world.region_point(rng, end_task), n_frames
        )
    return clips, tasks


def make_episode(
    world: SyntheticWorld,
    tasks: list[int] | np.ndarray,
    frames_per_task: int = 60,
    seed: int = 2,
) -> np.ndarray:
    """A robot episode ``[len(tasks) * ~frames_per_task, D]`` chaining the given tasks.

    Each task gets a slightly different number of frames and its own path, so the
    episode's timing does not line up with any clip's.
    """
    rng = np.random.default_rng(seed)
    parts = []
    for task in tasks:
        n = max(2, int(frames_per_task * rng.uniform(0.8, 1.25)))
        parts.append(
            world.path(rng, world.region_point(rng, int(task)), world.region_point(rng, int(task)), n)
        )
    return np.concatenate(parts, axis=0)
