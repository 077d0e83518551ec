"""Thumbnail strips of play clips: a few frames side by side, for the page's Imagine view.

A clip has frames to show when it arrived as a video (``POST /clips`` multipart: the strip is
kept at ``STORE/thumbnails/<clip id>.png`` once its row is durable) or when its ``meta.path``
names an episode of the served dataset (``rhyme reproduce``'s play stores do: the strip is
made from the dataset's frames on first request and cached the same way). A clip of bare
embeddings has none. The strips are a cache: losing them loses no clip.
"""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np

THUMBNAILS = "thumbnails"  # the folder under the store
FRAMES = 4  # frames per strip, evenly spaced over the clip
HEIGHT = 48  # px
_SAFE = re.compile(r"[^A-Za-z0-9._@-]")


def strip(frames: np.ndarray, count: int = FRAMES, height: int = HEIGHT) -> np.ndarray:
    """``count`` evenly spaced frames of a uint8 video ``[T, H, W, 3]``, each scaled to
    ``height`` px (nearest neighbour), side by side: ``[height, count * w, 3]``."""
    if frames.ndim != 4 or len(frames) == 0:
        raise ValueError(f"expected a video [T, H, W, 3], got shape {frames.shape}")
    picks = np.linspace(0, len(frames) - 1, min(count, len(frames))).round().astype(int)
    h, w = frames.shape[1:3]
    rows = (np.arange(height) * h / height).astype(int)
    width = max(1, round(w * height / h))
    cols = (np.arange(width) * w / width).astype(int)
    return np.concatenate([frames[i][rows][:, cols] for i in picks], axis=1)


def png_bytes(image: np.ndarray) -> bytes:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8)).save(buffer, format="PNG")
    return buffer.getvalue()


class Thumbnails:
    """The strips under ``folder``, one PNG per clip id."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)

    def path(self, clip_id: str) -> Path:
        return self.folder / f"{_SAFE.sub('_', clip_id)}.png"

    def save_strip(self, clip_id: str, image: np.ndarray) -> Path | None:
        """Keep a strip (``strip(frames)``) for ``clip_id``; None when it cannot be written (a
        full disk costs the strip only, never the clip)."""
        return self.save_png(clip_id, png_bytes(image))

    def save_png(self, clip_id: str, data: bytes) -> Path | None:
        from rhyme_common.atomic import atomic_path

        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            with atomic_path(self.path(clip_id), suffix=".png") as tmp:
                tmp.write_bytes(data)
        except OSError:
            return None
        return self.path(clip_id)

    def get(self, clip_id: str) -> bytes | None:
        path = self.path(clip_id)
        return path.read_bytes() if path.is_file() else None

    def remove(self, clip_id: str) -> None:
        self.path(clip_id).unlink(missing_ok=True)
