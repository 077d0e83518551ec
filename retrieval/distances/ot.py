r"""Optimal-transport distance between embedding sequences.

For sequences :math:`x \in \mathbb{R}^{n \times D}` and :math:`y \in \mathbb{R}^{m \times D}`
with unit rows, the cost is the cosine distance and the marginals are uniform:

.. math::
    C_{ij} = 1 - \langle x_i, y_j \rangle, \qquad a = \tfrac{1}{n}\mathbf{1}_n, \qquad
    b = \tfrac{1}{m}\mathbf{1}_m .

The entropic plan is

.. math::
    P^\star = \mathop{\arg\min}_{P \ge 0,\ P\mathbf{1} = a,\ P^\top\mathbf{1} = b}
        \langle P, C \rangle + \mathrm{reg} \sum_{ij} P_{ij} (\log P_{ij} - 1)

and the distance is the transport cost of that plan, :math:`d(x, y) = \langle P^\star, C \rangle`,
without the entropy term (``ot.sinkhorn2`` returns the same quantity).

Solver: Sinkhorn–Knopp scaling :math:`P = \mathrm{diag}(u) K \mathrm{diag}(v)`,
:math:`K_{ij} = \exp((f_i - C_{ij}) / \mathrm{reg})` with :math:`f_i = \min_j C_{ij}` as a
starting potential (every kernel row then holds a 1, so nothing underflows for
``reg >= MIN_REG``), float64 arithmetic, and scalings beyond 1e100 folded back into
the potentials (absorption, as in POT's ``sinkhorn_stabilized``). Each pair iterates
until the L1 error of its row marginal, :math:`\lVert P\mathbf{1} - a \rVert_1`, is below
``tol`` (the column marginal is exact after each update), or ``max_iter``. The
default ``tol = 1e-6`` gives distances within about 1e-6 of POT's converged value.
Pairs run independently, so a batch answer equals the pair-by-pair answer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from retrieval.distances import _kernels
from retrieval.embeddings import to_numpy
from retrieval.parallel import run_chunks

DEFAULT_REG = 0.05
DEFAULT_TOL = 1e-6
DEFAULT_MAX_ITER = 10_000
# Below this the starting kernel can underflow in float64 (exp(-2 / reg) < 1e-300).
MIN_REG = 0.005
# Pairs per kernel call: enough to amortise the call, small enough to stay in cache.
CHUNK = 256


@dataclass(frozen=True)
class SinkhornBatch:
    """Per-pair results of a batched solve."""

    distances: np.ndarray  # [B] float64, <P, C>
    marginal_error: np.ndarray  # [B] float64, ||P 1 - a||_1 of the returned plan
    iterations: np.ndarray  # [B] int64
    tol: float

    @property
    def converged(self) -> np.ndarray:
        return self.marginal_error < self.tol


def check_reg(reg: float) -> float:
    reg = float(reg)
    if not np.isfinite(reg) or reg < MIN_REG:
        raise ValueError(f"reg must be a finite number >= {MIN_REG}, got {reg}")
    return reg


def cost_matrices(x: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Cosine-distance costs ``C[b, i, j] = 1 - <x_i, ys[b, j]>`` as float32 ``[B, n, m]``."""
    x = np.asarray(x, dtype=np.float32)
    ys = np.asarray(ys, dtype=np.float32)
    n_pairs, m, dim = ys.shape
    sims = ys.reshape(n_pairs * m, dim) @ x.T  # one GEMM for the whole batch: [B*m, n]
    return np.ascontiguousarray(1.0 - sims.reshape(n_pairs, m, x.shape[0]).transpose(0, 2, 1))


def solve_sims(
    sims: np.ndarray,
    reg: float = DEFAULT_REG,
    tol: float = DEFAULT_TOL,
    max_iter: int = DEFAULT_MAX_ITER,
    parallel: bool = True,
) -> SinkhornBatch:
    """Solve pairs given similarities ``sims[b] = <x_i, y_j>`` (cost ``1 - sims``), float32 ``[B, n, m]``.

    ``parallel=False`` keeps everything in the calling thread (for callers that already
    run on the pool).
    """
    sims = np.ascontiguousarray(sims, dtype=np.float32)
    n_pairs = sims.shape[0]
    dist = np.empty(n_pairs)
    err = np.empty(n_pairs)
    iters = np.empty(n_pairs, dtype=np.int64)

    def solve(start: int, stop: int) -> None:
        _kernels.sinkhorn_uniform_kernel(
            sims[start:stop],
            reg,
            tol,
            int(max_iter),
            dist[start:stop],
            err[start:stop],
            iters[start:stop],
        )

    if parallel:
        run_chunks(solve, n_pairs, CHUNK)
    else:
        solve(0, n_pairs)
    return SinkhornBatch(distances=dist, marginal_error=err, iterations=iters, tol=float(tol))


def sinkhorn_costs(
    costs: Any,
    reg: float = DEFAULT_REG,
    tol: float = DEFAULT_TOL,
    max_iter: int = DEFAULT_MAX_ITER,
) -> SinkhornBatch:
    """Solve a batch of uniform-marginal entropic OT problems given their costs ``[B, n, m]``.

    Costs are expected in ``[0, 2]`` (cosine distances); any float32 costs work.
    """
    reg = check_reg(reg)
    costs = np.asarray(to_numpy(costs), dtype=np.float32)
    if costs.ndim == 2:
        costs = costs[None]
    if costs.ndim != 3 or 0 in costs.shape:
        raise ValueError(f"costs must be a non-empty [B, n, m] array, got shape {list(costs.shape)}")
    return solve_sims(1.0 - costs, reg, tol, max_iter)


def sinkhorn_distances(
    x: Any,
    ys: Any,
    reg: float = DEFAULT_REG,
    tol: float = DEFAULT_TOL,
    max_iter: int = DEFAULT_MAX_ITER,
) -> np.ndarray:
    """OT distances from one sequence ``x [n, D]`` to each of ``ys [B, m, D]`` (unit rows); float64 ``[B]``."""
    reg = check_reg(reg)
    x = np.ascontiguousarray(to_numpy(x), dtype=np.float32)
    ys = np.asarray(to_numpy(ys), dtype=np.float32)
    if ys.ndim == 2:
        ys = ys[None]
    n_pairs, m, dim = ys.shape
    out = np.empty(n_pairs)

    def solve(start: int, stop: int) -> None:
        block = ys[start:stop]
        # Candidate frames first ([B, m, n]): the GEMM output needs no transpose, and OT is symmetric.
        sims = (block.reshape(-1, dim) @ x.T).reshape(stop - start, m, len(x))
        out[start:stop] = solve_sims(sims, reg, tol, max_iter, parallel=False).distances

    run_chunks(solve, n_pairs, CHUNK)
    return out


def sinkhorn_distance(x: Any, y: Any, reg: float = DEFAULT_REG, tol: float = DEFAULT_TOL) -> float:
    """OT distance between two sequences (unit rows)."""
    return float(sinkhorn_distances(x, np.asarray(to_numpy(y))[None], reg=reg, tol=tol)[0])


def pot_sinkhorn_distance(x: Any, y: Any, reg: float = DEFAULT_REG, stop_thr: float = 1e-9) -> float:
    """Reference: the same distance through POT's log-domain Sinkhorn, one pair (float64)."""
    import ot

    x = np.asarray(to_numpy(x), dtype=np.float64)
    y = np.asarray(to_numpy(y), dtype=np.float64)
    cost = 1.0 - x @ y.T
    a = np.full(len(x), 1.0 / len(x))
    b = np.full(len(y), 1.0 / len(y))
    plan = ot.sinkhorn(a, b, cost, reg, method="sinkhorn_log", stopThr=stop_thr, numItermax=100_000)
    return float(np.sum(plan * cost))


def emd_distance(x: Any, y: Any) -> float:
    """Exact (unregularised) OT cost through POT's network simplex, one pair (float64)."""
    import ot

    x = np.asarray(to_numpy(x), dtype=np.float64)
    y = np.asarray(to_numpy(y), dtype=np.float64)
    cost = 1.0 - x @ y.T
    a = np.full(len(x), 1.0 / len(x))
    b = np.full(len(y), 1.0 / len(y))
    return float(ot.emd2(a, b, cost))
