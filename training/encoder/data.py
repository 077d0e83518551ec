"""Training data: unpaired robot videos and one demonstrator's play videos, held in memory.

Play clips are loaded *without* their task labels (training is unsupervised); paired
episodes are loaded only when the task-alignment loss is on, together with the segment
ranges that pair up their snippets.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from sim.dataset import KitchenDataset


@dataclass
class VideoSet:
    """Videos as uint8 arrays ``[T, H, W, 3]`` with their episode group paths."""

    names: list[str] = field(default_factory=list)
    videos: list[np.ndarray] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.videos)

    @property
    def frames(self) -> int:
        return int(sum(len(v) for v in self.videos))


@dataclass
class PairedSnippets:
    """Matching task snippets of robot episodes and the demonstrator's paired episodes.

    ``pairs[i] = (robot_index, robot_start, robot_end, demo_index, demo_start, demo_end)``
    indexes into ``robot`` and ``demo``.
    """

    robot: VideoSet
    demo: VideoSet
    pairs: list[tuple[int, int, int, int, int, int]]


@dataclass
class TrainingData:
    robot: VideoSet
    demo: VideoSet
    demonstrator: str
    paired: PairedSnippets | None = None


def load_videos(ds: KitchenDataset, split: str, demonstrator: str | None = None) -> VideoSet:
    out = VideoSet()
    for ep in ds.episodes(split, demonstrator):
        out.names.append(ep.path)
        out.videos.append(np.asarray(ep.group["frames"][:]))
    return out


def load_paired(ds: KitchenDataset, demonstrator: str, robot: VideoSet) -> PairedSnippets:
    """Snippet pairs: the same task's segment in ``robot/ep_i`` and ``paired/<demo>/ep_i``."""
    robot_index = {name.rsplit("/", 1)[-1]: i for i, name in enumerate(robot.names)}
    robot_segments = {ep.path.rsplit("/", 1)[-1]: ep.segments for ep in ds.episodes("robot")}
    demo = VideoSet()
    pairs: list[tuple[int, int, int, int, int, int]] = []
    for ep in ds.episodes("paired", demonstrator):
        key = ep.path.rsplit("/", 1)[-1]
        if key not in robot_index:
            continue
        d_idx = len(demo)
        demo.names.append(ep.path)
        demo.videos.append(np.asarray(ep.group["frames"][:]))
        demo_ranges = {task: (s, e) for task, s, e in ep.segments}
        for task, s, e in robot_segments.get(key, []):
            if task in demo_ranges and e > s:
                ds_, de = demo_ranges[task]
                if de > ds_:
                    pairs.append((robot_index[key], s, e, d_idx, ds_, de))
    return PairedSnippets(robot, demo, pairs)


def load_training_data(data_dir: str | Path, demonstrator: str, paired: bool = False) -> TrainingData:
    """Robot videos plus ``demonstrator``'s play videos (and paired snippets if ``paired``)."""
    ds = KitchenDataset(data_dir)
    if demonstrator not in ds.demonstrators:
        raise ValueError(f"unknown demonstrator {demonstrator!r}; this dataset has {ds.demonstrators}")
    robot = load_videos(ds, "robot")
    demo = load_videos(ds, "play", demonstrator)
    if not len(robot) or not len(demo):
        raise ValueError(
            f"{data_dir}: need robot episodes and {demonstrator} play clips (found {len(robot)}, {len(demo)})"
        )
    snippets = load_paired(ds, demonstrator, robot) if paired else None
    if paired and not snippets.pairs:
        raise ValueError(f"{data_dir}: no paired {demonstrator} snippets for the task-alignment loss")
    return TrainingData(robot, demo, demonstrator, snippets)


def window_indices(length: int, start: int, count: int) -> np.ndarray:
    """``start .. start + count - 1`` clamped to the last frame of a video of ``length`` frames."""
    return np.minimum(np.arange(start, start + count), length - 1)


def sample_sequences(videos: VideoSet, n: int, count: int, rng: np.random.Generator) -> torch.Tensor:
    """``n`` random videos, each a run of ``count`` consecutive frames -> uint8 ``[n, count, H, W, 3]``."""
    picks = rng.integers(0, len(videos), size=n)
    out = []
    for p in picks:
        video = videos.videos[int(p)]
        start = int(rng.integers(0, max(1, len(video) - count + 1)))
        out.append(video[window_indices(len(video), start, count)])
    return torch.from_numpy(np.stack(out))


def sample_spread(
    videos: VideoSet, n: int, count: int, slide: int, rng: np.random.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """``n`` random videos, each ``count`` sorted random frames spread over the whole video, and
    each frame's window partner ``t + slide`` (clamped) -> two uint8 ``[n, count, H, W, 3]``.

    The reference's sampling: every balanced SwAV problem then sees every part of the videos
    (every task of a robot episode), not one stretch of each.
    """
    picks = rng.integers(0, len(videos), size=n)
    first, last = [], []
    for p in picks:
        video = videos.videos[int(p)]
        idx = np.sort(rng.choice(len(video), size=count, replace=len(video) < count))
        first.append(video[idx])
        last.append(video[np.minimum(idx + slide, len(video) - 1)])
    return torch.from_numpy(np.stack(first)), torch.from_numpy(np.stack(last))


def sample_snippets(
    snippets: PairedSnippets, n: int, frames: int, slide: int, rng: np.random.Generator
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """``n`` distinct snippet pairs, each resampled to ``frames`` evenly spaced frames.

    Returns uint8 ``(robot_first, robot_last, demo_first, demo_last)``, each ``[n, frames, H, W, 3]``:
    the first and last images of every frame's window (``t`` and ``min(t + slide, T - 1)``).
    """
    picks = rng.choice(len(snippets.pairs), size=min(n, len(snippets.pairs)), replace=False)
    parts: list[list[np.ndarray]] = [[], [], [], []]
    for p in picks:
        ri, rs, re, di, ds_, de = snippets.pairs[int(p)]
        for k, (video, s, e) in enumerate(
            ((snippets.robot.videos[ri], rs, re), (snippets.demo.videos[di], ds_, de))
        ):
            idx = np.rint(np.linspace(s, e - 1, frames)).astype(np.int64)
            parts[2 * k].append(video[idx])
            parts[2 * k + 1].append(video[np.minimum(idx + slide, len(video) - 1)])
    rf, rl, df, dl = (torch.from_numpy(np.stack(p)) for p in parts)
    return rf, rl, df, dl
