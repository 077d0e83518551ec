"""Shared helpers for the encoder tests: small synthetic videos in which time matters."""

from __future__ import annotations

import numpy as np

from training.encoder.data import VideoSet


def synthetic_videos(n: int, t: int, seed: int, level: int = 0, square: int = 220) -> VideoSet:
    """``n`` noise videos of ``t`` 64 px frames (values ``level .. level + 60``), a bright
    ``square`` (value) moving across each, so neighbouring frames look alike."""
    rng = np.random.default_rng(seed)
    out = VideoSet()
    for i in range(n):
        base = rng.integers(level, level + 60, size=(t, 64, 64, 3), dtype=np.uint8)
        for k in range(t):
            p = (k * 2 + i * 5) % 48
            base[k, p : p + 12, p : p + 12] = square
        out.names.append(f"v/{i}")
        out.videos.append(base)
    return out
