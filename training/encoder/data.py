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

from rhyme_data.dataset import KitchenDataset
from training.encoder.augment import to_float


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


def resize_video(video: np.ndarray, size: int, chunk: int = 256) -> np.ndarray:
    """uint8 ``[T, H, W, 3]`` -> ``[T, size, size, 3]`` by the resize every step would do
    (``augment.to_float``: bilinear, antialiased), rounded back to uint8; a no-op at ``size``.

    Resizing once at load instead of every step changes a pixel by at most half a grey
    level and leaves the training stream (every random draw) as it was.
    """
    if video.shape[1] == video.shape[2] == size:
        return video
    out = np.empty((len(video), size, size, 3), dtype=np.uint8)
    for i in range(0, len(video), chunk):
        x = to_float(torch.from_numpy(np.ascontiguousarray(video[i : i + chunk])), size)
        out[i : i + chunk] = x.mul_(255.0).round_().clamp_(0, 255).to(torch.uint8).permute(0, 2, 3, 1).numpy()
    return out


def load_videos(
    ds: KitchenDataset, split: str, demonstrator: str | None = None, resize: int | None = None
) -> VideoSet:
    """The split's videos in memory (at ``resize`` px if given: ``resize_video``)."""
    out = VideoSet()
    for ep in ds.episodes(split, demonstrator):
        video = np.asarray(ep.group["frames"][:])
        out.names.append(ep.path)
        out.videos.append(video if resize is None else resize_video(video, resize))
    return out


PAIRED_ORDER_SEED = 0  # fixes which paired episodes a share takes, the same for every run


def paired_subset(keys: list[str], share: float) -> set[str]:
    """The first ``share`` of ``keys`` in one fixed random order (at least one when ``share > 0``).

    The order depends only on the sorted keys, so the subsets are nested: the 10 % a run
    fine-tunes on lies inside the 25 %, which lies inside the 50 % (the paper's Q5 curve then
    adds pairs rather than swapping them).
    """
    if not 0.0 <= share <= 1.0:
        raise ValueError(f"paired share must be within [0, 1], got {share}")
    ordered = sorted(keys)
    order = np.random.default_rng(PAIRED_ORDER_SEED).permutation(len(ordered))
    count = 0 if share == 0 else max(1, int(round(share * len(ordered))))
    return {ordered[i] for i in order[:count]}


def load_paired(
    ds: KitchenDataset, demonstrator: str, robot: VideoSet, share: float = 1.0, resize: int | None = None
) -> PairedSnippets:
    """Snippet pairs: the same task's segment in ``robot/ep_i`` and ``paired/<demo>/ep_i``, for
    the ``share`` of the paired episodes that ``paired_subset`` picks."""
    robot_index = {name.rsplit("/", 1)[-1]: i for i, name in enumerate(robot.names)}
    robot_segments = {ep.path.rsplit("/", 1)[-1]: ep.segments for ep in ds.episodes("robot")}
    episodes = [ep for ep in ds.episodes("paired", demonstrator) if ep.path.rsplit("/", 1)[-1] in robot_index]
    keep = paired_subset([ep.path.rsplit("/", 1)[-1] for ep in episodes], share)
    demo = VideoSet()
    pairs: list[tuple[int, int, int, int, int, int]] = []
    for ep in episodes:
        key = ep.path.rsplit("/", 1)[-1]
        if key not in keep:
            continue
        d_idx = len(demo)
        demo.names.append(ep.path)
        video = np.asarray(ep.group["frames"][:])
        demo.videos.append(video if resize is None else resize_video(video, resize))
        demo_ranges = {task: (s, e) for task, s, e in ep.segments}
        for task, s, e in robot_segments.get(key, []):
            if task in demo_ranges and e > s:
                ds_, de = demo_ranges[task]
                if de > ds_:
                    pairs.append((robot_index[key], s, e, d_idx, ds_, de))
    return PairedSnippets(robot, demo, pairs)


def load_training_data(
    data_dir: str | Path,
    demonstrator: str,
    paired: bool = False,
    paired_share: float = 1.0,
    resize: int | None = None,
) -> TrainingData:
    """Robot videos plus ``demonstrator``'s play videos (and, if ``paired``, the snippets of
    ``paired_share`` of the paired episodes), resized once to ``resize`` px if given."""
    ds = KitchenDataset(data_dir)
    if demonstrator not in ds.demonstrators:
        raise ValueError(f"unknown demonstrator {demonstrator!r}; this dataset has {ds.demonstrators}")
    robot = load_videos(ds, "robot", resize=resize)
    demo = load_videos(ds, "play", demonstrator, resize=resize)
    if not len(robot) or not len(demo):
        raise ValueError(
            f"{data_dir}: need robot episodes and {demonstrator} play clips (found {len(robot)}, {len(demo)})"
        )
    snippets = load_paired(ds, demonstrator, robot, paired_share, resize) if paired else None
    if paired and not snippets.pairs:
        raise ValueError(
            f"{data_dir}: no paired {demonstrator} snippets for the task-alignment loss"
            + (f" (paired share {paired_share})" if paired_share < 1 else "")
        )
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
