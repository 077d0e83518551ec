"""MP4s of ``/act`` rollouts, kept on disk for a while and served at ``/act/videos/{id}``.

They live in the store's own folder (``STORE/act-videos``), which the store's lock gives
to one server: whatever a crash leaves there is removed on the next start.
"""

from __future__ import annotations

import re
import secrets
import threading
import time
from pathlib import Path

import numpy as np
from fastapi import HTTPException

from rhyme_common.atomic import atomic_path
from sim.constants import CONTROL_HZ

ID_PATTERN = re.compile(r"^[0-9a-f]{32}$")
ACT_VIDEOS = "act-videos"  # the folder under the store


class RolloutVideos:
    """A folder of ``<id>.mp4``; the oldest go beyond ``max_count`` or after ``ttl_s``."""

    def __init__(self, folder: Path, ttl_s: float, max_count: int) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self._clear()  # a crashed server's videos: their ids died with it, nobody can fetch them
        self.ttl_s = float(ttl_s)
        self.max_count = int(max_count)
        self._made: dict[str, float] = {}
        self._lock = threading.Lock()

    def _clear(self) -> None:
        for path in self.folder.glob("*.mp4"):
            path.unlink(missing_ok=True)
        for path in self.folder.glob(".*.tmp.mp4"):
            path.unlink(missing_ok=True)

    def _sweep(self) -> None:
        now = time.monotonic()
        for vid, made in sorted(self._made.items(), key=lambda kv: kv[1]):
            if now - made > self.ttl_s or len(self._made) > self.max_count:
                self._made.pop(vid)
                (self.folder / f"{vid}.mp4").unlink(missing_ok=True)

    def add(self, frames: np.ndarray, fps: float = CONTROL_HZ) -> str:
        from rhyme_data.video import write_video

        vid = secrets.token_hex(16)
        # ".mp4" ends the temporary name too: the writer picks the container by it
        with atomic_path(self.folder / f"{vid}.mp4", suffix=".mp4") as tmp:
            write_video(tmp, frames, fps=fps)
        with self._lock:
            self._made[vid] = time.monotonic()
            self._sweep()
        return vid

    def path(self, video_id: str) -> Path:
        with self._lock:
            self._sweep()
            known = ID_PATTERN.match(video_id) is not None and video_id in self._made
        path = self.folder / f"{video_id}.mp4"
        if not known or not path.is_file():
            raise HTTPException(
                status_code=404,
                detail=f"no rollout video {video_id!r}: unknown, or expired ({self.ttl_s:g} s after it was made)",
            )
        return path

    def close(self) -> None:
        with self._lock:
            self._made.clear()
            self._clear()
