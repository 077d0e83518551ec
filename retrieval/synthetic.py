"""Structured synthetic embedding sequences for tests and benchmarks.

No trained encoder is needed to build and measure retrieval, but uniform random
vectors would make every distance look alike. The model here mimics what a
time-contrastive video encoder produces:

* a task is a region on the unit sphere: a centre, and a progress path through the
  region from the task's start to its end (``task_start`` -> ``task_end``);
* an execution of a task follows that path at its own speed (a random monotone time
  warp), shifted by an execution style offset (constant over the execution), plus
  temporally smooth drift and a little per-frame jitter; rows are normalised;
* demonstrator play is a stream of executions of random tasks with short
  transitions between them; play clips are windows cut from such streams, so they
  drift through one or two task regions;
* a robot episode chains given tasks, each over about ``frames_per_task`` frames,
  with an embodiment offset shared by all robot frames (mismatched execution).

All magnitudes are norms of the offsets (``style``, ``drift``, ``jitter``,
``embodiment``), relative to unit rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _unit(x: np.ndarray) -> np.ndarray:
    return (x / np.linalg.norm(x, axis=-1, keepdims=True)).astype(np.float32)


def _gauss(rng: np.random.Generator, shape: tuple[int, ...], norm: float) -> np.ndarray:
    """Gaussian vectors whose expected norm is about ``norm`` (last axis is the dimension)."""
    return rng.standard_normal(shape, dtype=np.float32) * np.float32(norm / np.sqrt(shape[-1]))


@dataclass(frozen=True)
class SyntheticWorld:
    task_start: np.ndarray  # [K, D] unit rows
    task_end: np.ndarray  # [K, D] unit rows
    style: float = 0.25
    drift: float = 0.12
    jitter: float = 0.05
    embodiment: np.ndarray | None = None  # [D] robot offset

    @property
    def dim(self) -> int:
        return int(self.task_start.shape[1])

    @property
    def n_tasks(self) -> int:
        return int(self.task_start.shape[0])

    def execution(self, rng: np.random.Generator, task: int, n_frames: int) -> np.ndarray:
        """One execution of ``task`` over ``n_frames`` frames (not yet normalised)."""
        s = np.linspace(0.0, 1.0, n_frames, dtype=np.float32) ** np.float32(rng.uniform(0.7, 1.4))
        path = (1 - s)[:, None] * self.task_start[task] + s[:, None] * self.task_end[task]
        return path + _gauss(rng, (self.dim,), self.style)[None, :]

    def noise(self, rng: np.random.Generator, n_frames: int) -> np.ndarray:
        """Smooth drift (a normalised random walk) plus per-frame jitter, ``[n_frames, D]``."""
        walk = np.cumsum(_gauss(rng, (n_frames, self.dim), 1.0), axis=0)
        walk /= np.float32(np.sqrt(max(n_frames, 1)))
        return walk * np.float32(self.drift) + _gauss(rng, (n_frames, self.dim), self.jitter)


def make_world(
    n_tasks: int = 16,
    dim: int = 256,
    seed: int = 0,
    progress: float = 0.9,
    style: float = 0.25,
    drift: float = 0.12,
    jitter: float = 0.05,
    embodiment: float = 0.2,
) -> SyntheticWorld:
    """Tasks with random centres; ``progress`` is the distance from a task's start to its end."""
    rng = np.random.default_rng(seed)
    centres = _unit(rng.standard_normal((n_tasks, dim)))
    direction = _unit(rng.standard_normal((n_tasks, dim)))
    start = _unit(centres - 0.5 * progress * direction)
    end = _unit(centres + 0.5 * progress * direction)
    offset = _gauss(rng, (dim,), embodiment) if embodiment > 0 else None
    return SyntheticWorld(start, end, style=style, drift=drift, jitter=jitter, embodiment=offset)


def play_stream(
    world: SyntheticWorld, rng: np.random.Generator, n_tasks: int
) -> tuple[np.ndarray, np.ndarray]:
    """A demonstrator play stream of ``n_tasks`` random executions: frames ``[L, D]`` and task per frame."""
    parts, labels = [], []
    previous = None
    for _ in range(n_tasks):
        task = int(rng.integers(world.n_tasks))
        body = world.execution(rng, task, int(rng.integers(40, 80)))
        if previous is not None:  # a short transition from the last pose to this task's start
            steps = int(rng.integers(4, 12))
            w = np.linspace(0, 1, steps + 2, dtype=np.float32)[1:-1, None]
            parts.append((1 - w) * previous + w * body[0])
            labels.append(np.full(steps, task))
        parts.append(body)
        labels.append(np.full(len(body), task))
        previous = body[-1]
    frames = np.concatenate(parts)
    return _unit(frames + world.noise(rng, len(frames))), np.concatenate(labels)


def make_clips(
    world: SyntheticWorld, n_clips: int, n_frames: int = 30, seed: int = 1, stride: int = 10
) -> tuple[np.ndarray, np.ndarray]:
    """Play clips ``[n_clips, n_frames, D]`` (float32, unit rows) and their majority task labels.

    Clips are windows every ``stride`` frames (random phase) of play streams.
    """
    rng = np.random.default_rng(seed)
    clips = np.empty((n_clips, n_frames, world.dim), dtype=np.float32)
    tasks = np.empty(n_clips, dtype=np.int64)
    filled = 0
    while filled < n_clips:
        frames, labels = play_stream(world, rng, 20)
        starts = np.arange(int(rng.integers(stride)), len(frames) - n_frames + 1, stride)
        take = starts[: n_clips - filled]
        window = np.arange(n_frames)
        clips[filled : filled + len(take)] = frames[take[:, None] + window]
        win_labels = labels[take[:, None] + window]
        tasks[filled : filled + len(take)] = [np.bincount(row).argmax() for row in win_labels]
        filled += len(take)
    order = rng.permutation(n_clips)  # windows of one stream should not sit next to each other
    return clips[order], tasks[order]


def make_episode(
    world: SyntheticWorld, tasks: list[int] | np.ndarray, frames_per_task: int = 60, seed: int = 2
) -> np.ndarray:
    """A robot episode ``[~len(tasks) * frames_per_task, D]`` chaining the given tasks."""
    rng = np.random.default_rng(seed)
    parts = [
        world.execution(rng, int(t), max(2, int(frames_per_task * rng.uniform(0.85, 1.15)))) for t in tasks
    ]
    frames = np.concatenate(parts)
    if world.embodiment is not None:
        frames = frames + world.embodiment[None, :]
    return _unit(frames + world.noise(rng, len(frames)))


def make_episodes(
    world: SyntheticWorld,
    n_episodes: int,
    tasks_per_episode: int = 4,
    frames_per_task: int = 60,
    seed: int = 3,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Robot episodes of distinct random tasks, and their task lists."""
    rng = np.random.default_rng(seed)
    task_lists = [rng.choice(world.n_tasks, tasks_per_episode, replace=False) for _ in range(n_episodes)]
    episodes = [
        make_episode(world, t, frames_per_task, seed=seed * 100_003 + i) for i, t in enumerate(task_lists)
    ]
    return episodes, task_lists
