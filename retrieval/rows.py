"""Growable arrays of fixed-shape rows, in RAM or in a memory-mapped file.

``ClipIndex`` keeps its largest per-clip array (the resampled clips) in ``Rows``. In RAM
it behaves like a plain array. Backed by a file, reads go through a read-only memory map,
so a query's working set is the pages it touches (a few thousand candidate clips), not
the store; writes go through ``os.pwrite``, so building a store does not map every page
into the process (the OS page cache holds what it can). Growing a file extends it
(sparse) and maps it again; rows already written stay.

Mapped pages that were read stay in the process's resident set until released, and the
kernel maps up to 64 KB around each page fault; over many queries that would be the
whole file. So readers report how many rows they read (``note_reads``) and, past
``map_budget`` bytes, the mapping is dropped from the resident set (``MADV_DONTNEED``;
the pages stay in the page cache, and the next read maps them again at a minor fault).

The file is a cache of the index's arrays, rebuilt from the SQLite store (the source of
truth) whenever an index is built; it holds raw rows, C order, no header.
"""

from __future__ import annotations

import contextlib
import mmap
import os
import threading
from pathlib import Path

import numpy as np

FAULT_AROUND = 64 << 10  # bytes the kernel may map per page fault (fault_around_bytes)
MAP_BUDGET = 2 << 30  # mapped bytes read before the mapping is released


class Rows:
    def __init__(
        self,
        row_shape: tuple[int, ...],
        dtype: np.dtype | type,
        capacity: int,
        path: Path | None = None,
        map_budget: int = MAP_BUDGET,
    ) -> None:
        self.row_shape = tuple(int(v) for v in row_shape)
        self.dtype = np.dtype(dtype)
        self.path = Path(path) if path is not None else None
        self.row_bytes = int(np.prod(self.row_shape, dtype=np.int64)) * self.dtype.itemsize
        self._fd: int | None = None
        self.map_budget = int(map_budget)
        self._mapped_estimate = 0  # bytes possibly mapped since the last release
        self._release_lock = threading.Lock()
        self.releases = 0
        self.capacity = 0
        self.data = np.empty((0, *self.row_shape), self.dtype)
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o600)
        self.grow(capacity, keep=0)

    @property
    def mapped(self) -> bool:
        return self._fd is not None

    def grow(self, capacity: int, keep: int) -> None:
        """Room for ``capacity`` rows; the first ``keep`` rows are kept."""
        capacity = max(1, int(capacity))
        if capacity <= self.capacity:
            return
        if self._fd is None:
            data = np.empty((capacity, *self.row_shape), self.dtype)
            data[:keep] = self.data[:keep]
        else:
            os.ftruncate(self._fd, capacity * self.row_bytes)
            data = np.memmap(self.path, dtype=self.dtype, mode="r", shape=(capacity, *self.row_shape))
        self.data, self.capacity = data, capacity

    def note_reads(self, rows: int, contiguous: bool = False) -> None:
        """Count ``rows`` rows read through the map (gathered, or one contiguous run); release past the budget."""
        if self._fd is None:
            return
        per_row = self.row_bytes if contiguous else max(self.row_bytes, FAULT_AROUND)
        with self._release_lock:
            self._mapped_estimate += int(rows) * per_row
            if self._mapped_estimate <= self.map_budget:
                return
            self._mapped_estimate = 0
            self.releases += 1
        self.release()

    def release(self) -> None:
        """Drop the mapped pages from this process's resident set (readers refault them as needed)."""
        raw = getattr(self.data, "_mmap", None)
        if raw is not None:
            raw.madvise(mmap.MADV_DONTNEED)

    def write(self, start: int, values: np.ndarray) -> None:
        """Rows ``start .. start + len(values)`` become ``values`` (cast to this dtype)."""
        values = np.ascontiguousarray(values, dtype=self.dtype)
        if self._fd is None:
            self.data[start : start + len(values)] = values
            return
        buf = memoryview(values).cast("B")
        offset, done = start * self.row_bytes, 0
        while done < len(buf):  # pwrite may write less than asked
            done += os.pwrite(self._fd, buf[done:], offset + done)

    def copy_row(self, src: int, dst: int) -> None:
        self.write(dst, np.array(self.data[src : src + 1]))

    def nbytes_resident(self, size: int) -> int:
        """Bytes of the first ``size`` rows held in RAM (0 for a file: the page cache holds them)."""
        return 0 if self._fd is not None else size * self.row_bytes

    def close(self) -> None:
        if self._fd is not None:
            self.data = np.empty((0, *self.row_shape), self.dtype)
            os.close(self._fd)
            self._fd = None
            self.capacity = 0

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # interpreter shutdown
            self.close()


__all__ = ["Rows"]
