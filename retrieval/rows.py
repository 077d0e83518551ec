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

Searches compute in float32, so ``take``/``block`` can widen float16 rows as they copy
them (``dtype=np.float32``): one compiled pass per row while it is in cache, exact
(``half_bits_to_float_bits``). numpy's own float16 cast does not use the CPU's
conversion instructions here and took 2 ns per value (measured: 16-20 ms for the 1,080
clips of one 300k-clip query segment, more than reading them).
"""

from __future__ import annotations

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


@njit(nogil=True, cache=True, inline="always")
def _subnormal_half_bits(h):  # pragma: no cover - compiled
    """float32 bits of a float16 with exponent field 0: ``m * 2^-24`` renormalised (exact)."""
    sign = (h & 0x8000) << 16
    m = h & 0x3FF
    if m == 0:
        return sign
    p = 9
    while (m >> p) == 0:
        p -= 1
    return sign | ((p + 103) << 23) | ((m << (23 - p)) & 0x7FFFFF)


@njit(nogil=True, cache=True)
def half_bits_to_float_bits(src, dst):  # pragma: no cover - compiled
    """IEEE float16 bits ``src`` (uint16 ``[k]``) to float32 bits ``dst`` (uint32 ``[k]``), exactly.

    Normal numbers, infinities and NaNs: shift the exponent and mantissa into place and
    rebias the exponent by 127 - 15 = 112 (by 2 * 112 for the all-ones exponent), a
    loop LLVM vectorises; the rare subnormals (|x| < 6.1e-5) are redone in a second pass.
    """
    n = src.shape[0]
    for i in range(n):
        h = np.uint32(src[i])
        em = h & 0x7FFF
        bits = (em << 13) + (112 << 23)
        if em >= 0x7C00:
            bits += 112 << 23
        dst[i] = bits | ((h & 0x8000) << 16)
    for i in range(n):
        h = np.uint32(src[i])
        if (h & 0x7C00) == 0:
            dst[i] = _subnormal_half_bits(h)


@njit(nogil=True, cache=True)
def _gather_half_to_float(src, slots, out):  # pragma: no cover - compiled
    """Rows ``slots`` of uint16 ``src [N, k]`` widened into uint32 ``out [n, k]``."""
    for i in range(slots.shape[0]):
        half_bits_to_float_bits(src[slots[i]], out[i])


@njit(nogil=True, cache=True)
def _pread_half_rows(fd, slots, row_bytes, buf, out):  # pragma: no cover - compiled
    """``_pread_rows`` for float16 rows widened on the way: ``buf`` uint16 ``[k]``, ``out`` uint32 ``[n, k]``."""
    for i in range(slots.shape[0]):
        got = _pread(fd, buf.ctypes.data, row_bytes, slots[i] * row_bytes)
        if got != row_bytes:
            return i
        half_bits_to_float_bits(buf, out[i])
    return -1


def to_float32(values: np.ndarray) -> np.ndarray:
    """``values`` as float32; float16 through ``half_bits_to_float_bits`` (exact, vectorised)."""
    if values.dtype != np.float16:
        return values.astype(np.float32, copy=False)
    src = np.ascontiguousarray(values)
    out = np.empty(src.shape, np.float32)
    if src.size:
        half_bits_to_float_bits(src.reshape(-1).view(np.uint16), out.reshape(-1).view(np.uint32))
    return out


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

    def take(self, slots: np.ndarray, dtype: np.dtype | type | None = None) -> np.ndarray:
        """A new array of the rows at ``slots``, ``[len(slots), *row_shape]``, as ``dtype`` (default: stored)."""
        slots = np.ascontiguousarray(slots, dtype=np.int64)
        dtype = self.dtype if dtype is None else np.dtype(dtype)
        if dtype == np.float32 and self.dtype == np.float16:
            return self._take_widened(slots)
        if self._fd is None:
            return self.data[slots].astype(dtype, copy=False)
        return self._take_file(slots).astype(dtype, copy=False)

    def _take_widened(self, slots: np.ndarray) -> np.ndarray:
        """float16 rows at ``slots`` as float32, widened row by row as they are copied."""
        out = np.empty((len(slots), *self.row_shape), np.float32)
        if not len(slots):
            return out
        wide = out.reshape(len(slots), -1).view(np.uint32)
        if self._fd is None:
            _gather_half_to_float(self.data.reshape(len(self.data), -1).view(np.uint16), slots, wide)
            return out
        buf = np.empty(self.row_bytes // 2, np.uint16)
        short = _pread_half_rows(self._fd, slots, self.row_bytes, buf, wide)
        if short >= 0:  # rare (a signal): finish the rest through the plain path
            out[short:] = to_float32(self._take_file(slots[short:]))
        return out

    def _take_file(self, slots: np.ndarray) -> np.ndarray:
        out = np.empty((len(slots), *self.row_shape), self.dtype)
        if not len(slots):
            return out
        raw = out.view(np.uint8).reshape(len(slots), self.row_bytes)
        short = _pread_rows(self._fd, slots, self.row_bytes, raw)
        if short >= 0:  # rare (a signal): finish in Python, which retries partial reads
            for i in range(short, len(slots)):
                raw[i] = np.frombuffer(self._read(int(slots[i]) * self.row_bytes, self.row_bytes), np.uint8)
        return out

    def block(self, start: int, stop: int, dtype: np.dtype | type | None = None) -> np.ndarray:
        """A new array of rows ``start:stop`` as ``dtype`` (default: stored); one read for a file."""
        dtype = self.dtype if dtype is None else np.dtype(dtype)
        if self._fd is None:
            rows = self.data[start:stop]
        else:
            buf = self._read(start * self.row_bytes, (stop - start) * self.row_bytes)
            rows = np.frombuffer(buf, self.dtype).reshape(stop - start, *self.row_shape)
        if dtype == np.float32 and self.dtype == np.float16:
            return to_float32(rows)
        return np.array(rows, dtype=dtype)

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
        # Not contextlib.suppress: at interpreter shutdown module globals may already be None.
        try:  # noqa: SIM105
            self.close()
        except Exception:
            pass


__all__ = ["Rows"]
