r"""Squared distances from a batch of queries to every centroid, in one pass over the centroids.

For queries :math:`q_1..q_Q` and centroids :math:`c_1..c_N` (float32 rows),

.. math::
    d^2_{sj} = \lVert c_j \rVert^2 - 2 \langle q_s, c_j \rangle + \lVert q_s \rVert^2 ,

one GEMM ``[Q, D] x [D, b]`` per block of ``b`` centroids, blocks spread over the kernel
pool, so the ``N x D`` array is read from memory once for all of a query's segments.
At 100k+ centroids a pass costs memory bandwidth, not arithmetic; FAISS's exact index
reads the array once per segment (its batched BLAS path measured no faster for a query's
4 segments: docs/BENCHMARKS.md), which is why the certified search scans here instead.

Rounding: with :math:`\lVert q \rVert, \lVert c \rVert \le 1` (centroids of unit rows) the
float32 expansion is within ~1e-6 of the exact squared distance, as in FAISS's own BLAS
path; the certificate's ``FLOAT_SLACK`` (``distances.bounds``) covers it.
"""

from __future__ import annotations

import numpy as np

from retrieval.parallel import run_chunks

BLOCK = 16_384  # centroids per GEMM (and per pool task)


def squared_norms(x: np.ndarray) -> np.ndarray:
    """``||x_i||^2`` per row, summed in float64, returned as float32."""
    return np.einsum("ij,ij->i", x, x, dtype=np.float64).astype(np.float32)


def sq_l2_matrix(
    queries: np.ndarray, base: np.ndarray, base_sq: np.ndarray | None = None, block: int = BLOCK
) -> np.ndarray:
    """``[Q, N]`` float32 squared L2 distances from ``queries [Q, D]`` to ``base [N, D]``.

    ``base_sq`` are the base rows' squared norms when the caller keeps them (``squared_norms``).
    """
    queries = np.ascontiguousarray(queries, dtype=np.float32)
    if queries.ndim != 2 or base.ndim != 2 or queries.shape[1] != base.shape[1]:
        raise ValueError(f"queries {queries.shape} and base {base.shape} must be [Q, D] and [N, D]")
    if base_sq is None:
        base_sq = squared_norms(base)
    q_sq = squared_norms(queries)[:, None]
    out = np.empty((len(queries), len(base)), np.float32)

    def fill(start: int, stop: int) -> None:
        part = out[:, start:stop]
        np.matmul(queries, base[start:stop].T, out=part)
        part *= -2.0
        part += base_sq[start:stop][None, :]
        part += q_sq

    run_chunks(fill, len(base), block)
    return out


def smallest(values: np.ndarray, m: int) -> np.ndarray:
    """Indices of the ``m`` smallest of ``values [N]``, ascending (ties by index).

    A threshold from a strided sample first cuts the row to a few times ``m`` entries
    (one comparison per entry, where a full ``argpartition`` of 100k costs ~2 ms); the
    exact selection then runs on that cut, or on the whole row if the cut came out short.
    """
    n = len(values)
    m = min(int(m), n)
    if m <= 0:
        return np.empty(0, np.int64)
    pool = np.arange(n)
    if n > 64 * m:
        stride = n // (16 * m)  # ~16 m samples; their 4m-th smallest keeps ~4m entries on average
        sample = values[::stride]
        rank = min(len(sample) - 1, 4 * m * len(sample) // n + 1)
        threshold = np.partition(sample, rank)[rank]
        cut = np.flatnonzero(values <= threshold)
        if len(cut) >= m:
            pool = cut
    vals = values[pool]
    if len(pool) > m:
        keep = np.argpartition(vals, m - 1)[:m]
        top = np.sort(pool[keep])  # index order, so the stable sort below breaks ties by index
    else:
        top = pool
    return top[np.argsort(values[top], kind="stable")]


__all__ = ["BLOCK", "smallest", "sq_l2_matrix", "squared_norms"]
