"""Growable arrays of fixed-shape rows, in RAM or in a memory-mapped file.

``ClipIndex`` keeps its two large per-clip arrays (the resampled clips and their sketches)
in ``Rows``. In RAM they behave like a plain array. Backed by a file, reads go through a
read-only memory map, so a query's working set is the pages it touches (a few hundred
candidate clips), not the store; writes go through ``os.pwrite``, so building a store
does not map every page into the process either (the OS page cache holds what it can).
Growing a file extends it (sparse) and maps it again; rows already written stay.

The file is a cache of the index's arrays, rebuilt from the SQLite store (the source of
truth) whenever an index is built; it holds raw rows, C order, no header.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import numpy as np


class Rows:
    def __init__(
        self, row_shape: tuple[int, ...], dtype: np.dtype | type, capacity: int, path: Path | None = None
    ) -> None:
        self.row_shape = tuple(int(v) for v in row_shape)
        self.dtype = np.dtype(dtype)
        self.path = Path(path) if path is not None else None
        self.row_bytes = int(np.prod(self.row_shape, dtype=np.int64)) * self.dtype.itemsize
        self._fd: int | None = None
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
