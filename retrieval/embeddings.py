"""Checking and normalising embedding sequences at the boundary.

The contract (DESIGN.md) is float32 ``[T, D]`` with L2-normalised rows. Callers may
send rows of any positive norm: they are normalised here, once, so that every
distance downstream can rely on unit rows (``1 - <x, y> = ||x - y||^2 / 2``).
Zero rows have no direction and are rejected, as are NaN/Inf and ragged input.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from retrieval.errors import DimensionMismatch, InvalidEmbeddings


def to_numpy(array: Any) -> np.ndarray:
    """A numpy view of a numpy array, torch tensor (any device) or nested list."""
    if hasattr(array, "detach") and hasattr(array, "cpu"):  # torch.Tensor, without importing torch
        array = array.detach().cpu().numpy()
    return np.asarray(array)


def as_embedding_sequence(
    embeddings: Any,
    dim: int | None = None,
    name: str = "embeddings",
    max_frames: int | None = None,
) -> np.ndarray:
    """Validate ``embeddings`` as one sequence ``[T, D]`` and return it float32 with unit rows.

    Raises InvalidEmbeddings (or DimensionMismatch) with a message naming the problem.
    """
    try:
        array = to_numpy(embeddings)
        if array.dtype == object:
            raise ValueError("ragged")
        array = array.astype(np.float64, copy=False)
    except (ValueError, TypeError) as exc:
        raise InvalidEmbeddings(
            f"{name} must be a rectangular list of frames, each a list of numbers of the same length"
        ) from exc
    if array.size == 0:
        raise InvalidEmbeddings(f"{name} is empty (shape {list(array.shape)}); send at least one frame")
    if array.ndim != 2:
        raise InvalidEmbeddings(f"{name} must be 2-D [frames, dim], got shape {list(array.shape)}")
    n_frames, width = array.shape
    if n_frames == 0 or width == 0:
        raise InvalidEmbeddings(f"{name} is empty (shape {list(array.shape)})")
    if max_frames is not None and n_frames > max_frames:
        raise InvalidEmbeddings(f"{name} has {n_frames} frames, more than the limit of {max_frames}")
    if dim is not None and width != dim:
        raise DimensionMismatch(f"{name} have dimension {width} but this store holds {dim}-d embeddings")
    finite = np.isfinite(array)
    if not finite.all():
        frame, col = np.argwhere(~finite)[0]
        raise InvalidEmbeddings(
            f"{name} contain non-finite values (NaN or Inf), first at frame {int(frame)}, dim {int(col)}"
        )
    # Only a row of zeros has no direction (the OpenAPI schema says so: no row of all 0). Every
    # other finite row normalises, however small or large its values: scaled by its largest
    # |value| first, its norm neither underflows (1e-320) nor overflows (1e308).
    peak = np.abs(array).max(axis=1)
    if (peak == 0).any():
        frame = int(np.argmax(peak == 0))
        raise InvalidEmbeddings(f"{name} frame {frame} is a zero vector; every frame needs a direction")
    array = array / peak[:, None]
    return (array / np.linalg.norm(array, axis=1)[:, None]).astype(np.float32)


def normalise_batch(clips: np.ndarray) -> np.ndarray:
    """Unit rows for an already-checked float array ``[..., D]`` (float32 result)."""
    clips = np.asarray(clips, dtype=np.float32)
    return clips / np.linalg.norm(clips, axis=-1, keepdims=True)
