"""Atomic file writes: a reader sees the old file or the new one, never half of one.

Every cache and checkpoint of the project is written through ``atomic_path``. The temporary
file has a name of its own (process id and a random tag), in the target's folder so that
``os.replace`` stays on one file system, and is created by the writer, so it gets the usual
permissions rather than ``mkstemp``'s owner-only ones. Two processes that fill the same cache
at once (two policy trainings that embed one dataset) each write their own file and the last
rename wins, instead of one renaming the other's half-written file away.
"""

from __future__ import annotations

import contextlib
import os
import uuid
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str = "") -> Iterator[Path]:
    """Yield a fresh temporary path beside ``path``; on success rename it onto ``path``.

    ``suffix`` ends the temporary name (``".npz"`` for ``np.savez``, which appends one to a
    name without it). On an exception the temporary file is removed and ``path`` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{uuid.uuid4().hex[:12]}.tmp{suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: str | Path, text: str) -> None:
    """``Path.write_text``, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
