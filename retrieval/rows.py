"""Growable arrays of fixed-shape rows, in RAM or in a file read with ``pread``.

``ClipIndex`` keeps its largest per-clip array (the resampled clips) in ``Rows``. In RAM
it behaves like a plain array. Backed by a file, writes go through ``os.pwrite`` and the
searches read the rows they score with ``pread`` (``take``: a compiled loop, one call per
row, no Python per row), so the process holds only what a query copies out; the OS page
cache keeps the hot part of the file. Growing a file extends it (sparse); rows already
written stay.

Why not a memory map: a mapped page that was read stays in the process's resident set,
and the kernel maps whole page-cache folios around each fault (measured here: one query
of 4 segments over a 300k-clip file, ~5k rows read, mapped 3.6 GB); over a few queries
the RSS is the file. ``data`` is still a read-only map of the file, for code that wants
an array view (tests, small tools); the searches use ``take`` and ``block``.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
from pathlib import Path

import numpy as np
from numba import njit

_libc = ctypes.CDLL(None, use_errno=True)
_pread = _libc.pread
_pread.restype = ctypes.c_ssize_t
_pread.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_longlong]


@njit(nogil=True, cache=True)
def _pread_rows(fd, slots, row_bytes, out):  # pragma: no cover - compiled
    """Row ``slots[i]`` of the file into ``out[i]`` (uint8 ``[n, row_bytes]``); the first short read's i, or -1."""
    for i in range(slots.shape[0]):
        got = _pread(fd, out[i].ctypes.data, row_bytes, slots[i] * row_bytes)
        if got != row_bytes:
            return i
    return -1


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
    def in_file(self) -> bool:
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

    def take(self, slots: np.ndarray) -> np.ndarray:
        """A new array of the rows at ``slots``, ``[len(slots), *row_shape]``."""
        slots = np.ascontiguousarray(slots, dtype=np.int64)
        if self._fd is None:
            return self.data[slots]
        out = np.empty((len(slots), *self.row_shape), self.dtype)
        if not len(slots):
            return out
        raw = out.view(np.uint8).reshape(len(slots), self.row_bytes)
        short = _pread_rows(self._fd, slots, self.row_bytes, raw)
        if short >= 0:  # rare (a signal): finish in Python, which retries partial reads
            for i in range(short, len(slots)):
                raw[i] = np.frombuffer(self._read(int(slots[i]) * self.row_bytes, self.row_bytes), np.uint8)
        return out

    def block(self, start: int, stop: int) -> np.ndarray:
        """A new array of rows ``start:stop`` (one read for a file)."""
        if self._fd is None:
            return np.array(self.data[start:stop])
        buf = self._read(start * self.row_bytes, (stop - start) * self.row_bytes)
        return np.frombuffer(buf, self.dtype).reshape(stop - start, *self.row_shape).copy()

    def _read(self, offset: int, size: int) -> bytes:
        assert self._fd is not None
        parts, done = [], 0
        while done < size:
            chunk = os.pread(self._fd, size - done, offset + done)
            if not chunk:
                raise OSError(f"{self.path}: short read at byte {offset + done}")
            parts.append(chunk)
            done += len(chunk)
        return b"".join(parts)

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
        self.write(dst, self.take(np.array([src])))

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
