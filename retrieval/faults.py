"""The faults a store meets in the field, recognised: a full disk, and the space it leaves.

SQLite answers a write that finds no room with ``SQLITE_FULL`` ("database or disk is full")
and has then already rolled the statement's transaction back; an ``OSError`` with
``ENOSPC`` is the same fault met by a file the store writes beside it (the on-disk index, a
rollout video). Both leave the store as it was before the write: nothing partial is
visible and every acknowledged write is still there, so the store stays readable, and a
write succeeds again as soon as space is freed (no restart). ``DiskState`` remembers the
last refusal so that ``/healthz`` and ``/metrics`` can say why writes are refused.
"""

from __future__ import annotations

import errno
import shutil
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from retrieval.errors import RetrievalError


class StoreFull(RetrievalError):
    """A write found no space on the store's filesystem; nothing of it was written."""

    def __init__(self, message: str, directory: Path, free_bytes: int | None) -> None:
        super().__init__(message)
        self.directory = directory
        self.free_bytes = free_bytes


def is_disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` is the filesystem running out of space (SQLite's or the OS's)."""
    if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return True
    if isinstance(exc, sqlite3.Error):
        code = getattr(exc, "sqlite_errorcode", None)
        if code == sqlite3.SQLITE_FULL:
            return True
        return "database or disk is full" in str(exc)
    return False


def free_bytes(path: str | Path) -> int | None:
    """Bytes free to an unprivileged writer on ``path``'s filesystem (None if it cannot be read)."""
    try:
        return int(shutil.disk_usage(path).free)
    except OSError:
        return None


@dataclass
class DiskState:
    """Whether the last write to a store found its disk full, for health checks and metrics.

    ``refused`` counts every write refused for lack of space since the store was opened;
    ``full_since`` is the wall time of the first refusal of the current episode, cleared by
    the next write that succeeds.
    """

    directory: Path
    refused: int = 0
    full_since: float | None = None

    def __post_init__(self) -> None:
        self._lock = threading.Lock()

    def refuse(self, what: str) -> StoreFull:
        """Record a refused write and return the error that says so (for the caller to raise)."""
        free = free_bytes(self.directory)
        with self._lock:
            self.refused += 1
            if self.full_since is None:
                self.full_since = time.time()
        room = "unknown" if free is None else f"{free:,} bytes"
        return StoreFull(
            f"the store at {self.directory} is out of disk space ({room} free on its filesystem): "
            f"{what} was refused, and nothing of it is stored; free space there and retry "
            "(reads and searches keep working)",
            self.directory,
            free,
        )

    def wrote(self) -> None:
        """A write succeeded: the disk has room again."""
        if self.full_since is not None:
            with self._lock:
                self.full_since = None

    @property
    def full(self) -> bool:
        return self.full_since is not None

    def report(self) -> dict:
        """``{"writable", "full_since", "refused_writes", "free_bytes"}`` for ``/healthz``."""
        return {
            "writable": not self.full,
            "full_since": self.full_since,
            "refused_writes": self.refused,
            "free_bytes": free_bytes(self.directory),
        }
