"""Segmenting a query and resampling sequences to a fixed number of frames.

Both are deterministic, so the same robot episode always gives the same chunks and
the same answer: chunk ``k`` of ``S`` covers frames ``[k * (T // S), (k + 1) * (T // S))``
and the last chunk also takes the remainder; a sequence of ``n`` frames is resampled
to ``F`` frames by taking the frames at ``round(linspace(0, n - 1, F))`` (so the
first and last frames are always kept, frames repeat when ``n < F``).
"""

from __future__ import annotations

import numpy as np


def segment_bounds(n_frames: int, segments: int) -> list[tuple[int, int]]:
    """Contiguous ``[start, end)`` bounds of ``segments`` chunks; the remainder goes to the last."""
    if segments < 1:
        raise ValueError(f"segments must be at least 1, got {segments}")
    if n_frames < segments:
        raise ValueError(f"the sequence has {n_frames} frames, fewer than the {segments} segments asked for")
    step = n_frames // segments
    bounds = [(k * step, (k + 1) * step) for k in range(segments)]
    bounds[-1] = (bounds[-1][0], n_frames)
    return bounds


def resample_indices(n_frames: int, target: int) -> np.ndarray:
    """Indices of ``target`` evenly spaced frames of a sequence of ``n_frames`` (rounded linspace)."""
    if n_frames < 1 or target < 1:
        raise ValueError(f"cannot resample {n_frames} frames to {target}")
    return np.rint(np.linspace(0.0, n_frames - 1, target)).astype(np.int64)


def resample_frames(embeddings: np.ndarray, target: int) -> np.ndarray:
    """``embeddings[resample_indices(len(embeddings), target)]`` as a new contiguous array."""
    return np.ascontiguousarray(embeddings[resample_indices(len(embeddings), target)])
