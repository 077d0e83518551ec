r"""Lower bounds on the OT distance, from clip centroids and sorted projections.

For unit rows, :math:`C_{ij} = 1 - \langle x_i, y_j \rangle = \lVert x_i - y_j \rVert^2 / 2`.

**Centroid bound** (DESIGN.md). For any coupling :math:`P` of the uniform marginals,
Jensen's inequality (the squared norm is convex) gives

.. math::
    \langle P, C \rangle = \tfrac12 \textstyle\sum_{ij} P_{ij} \lVert x_i - y_j \rVert^2
    \ \ge\ \tfrac12 \lVert \bar x - \bar y \rVert^2 ,

so it bounds the exact EMD and any plan with those marginals.

**Sliced refinement.** Split :math:`\mathbb{R}^D` by an orthonormal :math:`U \in \mathbb{R}^{D \times r}`
into :math:`\mathrm{span}(U)` and its complement. The squared distance splits likewise; the
complement part is bounded by Jensen as above and each direction :math:`u_k` by the
exact 1-D optimal transport between the projected frames (sorted values, i.e.
quantile functions :math:`Q`), each part minimised on its own:

.. math::
    \mathrm{EMD}(x, y) \ \ge\ \tfrac12 \Big( \lVert \Pi_\perp (\bar x - \bar y) \rVert^2
    + \textstyle\sum_k \int_0^1 (Q_{u_k \cdot x}(t) - Q_{u_k \cdot y}(t))^2 \, dt \Big).

The clip's :math:`m` projected values are sorted once at insert; the query's quantile
function is averaged over the clip's :math:`m` equal blocks (an orthogonal projection
in :math:`L^2[0, 1]`, so the bound stays valid for any query length).

**Dual bound** (needs the pair's costs, not its Sinkhorn iterations). Any potentials with
:math:`f_i + g_j \le C_{ij}` give :math:`\mathrm{EMD} \ge \tfrac1n \sum_i f_i + \tfrac1m \sum_j g_j`
(weak duality). The c-transform pair :math:`f_i = \min_j C_{ij}`,
:math:`g_j = \min_i (C_{ij} - f_i) \ge 0` is feasible by construction, and so is the pair
built columns first; the bound is the larger. The search computes it from the costs of
a gathered candidate and skips Sinkhorn for a pair that it already puts above the
best distance.

**Sinkhorn plans.** Our plans have one exact marginal and the other within ``tol``
in L1 of uniform. Moving that much mass changes a transport cost by at most
:math:`\max C \cdot \lVert a' - a \rVert_1 / 2 \le` ``tol`` (costs lie in [0, 2]), and an
entropic plan costs at least the EMD of its own marginals, so every Sinkhorn distance
we report is at least ``EMD - tol`` (for the dual bound: its potentials range over
at most 2, so moving that mass lowers the dual value by at most ``tol`` too). ``certified`` subtracts ``tol`` and ``FLOAT_SLACK``
(float32 rounding in centroid distances, GEMM costs and :math:`|x|^2 = 1`, each about
1e-6) from a bound: a candidate whose certified bound exceeds the best distance
found cannot beat it.

**Rows not exactly unit** (clips stored as float16, rounded by up to ~5e-4 per entry).
Our cost is :math:`C_{ij} = 1 - \langle x_i, y_j \rangle`, and for any rows

.. math::
    C_{ij} = \tfrac12 \lVert x_i - y_j \rVert^2 - \tfrac12 (\lVert x_i \rVert^2 - 1)
    - \tfrac12 (\lVert y_j \rVert^2 - 1),

so under uniform marginals :math:`\langle P, C \rangle` is the squared-distance transport cost
(which both bounds above bound, for any rows) minus :math:`(\nu_x + \nu_y) / 2`, with
:math:`\nu_x = \mathrm{mean}_i \lVert x_i \rVert^2 - 1` the clip's *norm excess*. The index keeps
:math:`\nu` per stored clip and ``certified`` subtracts the pair's; the bounds then hold
for the stored rows exactly as before, with no extra slack.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from retrieval.distances import _kernels
from retrieval.embeddings import to_numpy

# float32 rounding in centroid distances, GEMM costs and |x|^2 = 1 is ~1e-6; 10x margin.
FLOAT_SLACK = 1e-5


def centroid(x: Any) -> np.ndarray:
    return np.asarray(to_numpy(x), dtype=np.float64).mean(axis=0)


def centroid_lower_bound(x: Any, y: Any) -> float:
    """``||mean(x) - mean(y)||^2 / 2``: a lower bound on the exact OT cost (unit rows)."""
    diff = centroid(x) - centroid(y)
    return float(diff @ diff) / 2.0


def certified(
    bound: Any, marginal_tol: float, float_slack: float = FLOAT_SLACK, norm_excess: Any = 0.0
) -> np.ndarray:
    """A lower bound on the squared-distance EMD turned into one on our Sinkhorn distances.

    ``norm_excess`` is the pair's ``nu_x + nu_y`` (0 for unit rows; module docstring).
    """
    return (
        np.asarray(bound, dtype=np.float64)
        - marginal_tol
        - float_slack
        - 0.5 * np.asarray(norm_excess, dtype=np.float64)
    )


def certified_bound(
    centroid_sq_dist: Any, marginal_tol: float, float_slack: float = FLOAT_SLACK, norm_excess: Any = 0.0
) -> np.ndarray:
    """Certified lower bound from the squared centroid distance ``||x̄ - ȳ||^2``."""
    return certified(
        0.5 * np.maximum(np.asarray(centroid_sq_dist, dtype=np.float64), 0.0),
        marginal_tol,
        float_slack,
        norm_excess,
    )


def dual_lower_bounds(sims: np.ndarray) -> np.ndarray:
    """The dual bound (module docstring) per pair, given similarities ``sims [B, n, m]`` (cost ``1 - sims``).

    Unlike the centroid and sliced bounds it is computed from the costs themselves, so it
    holds for any rows (no norm excess); ``certified`` turns it into one on Sinkhorn distances.
    """
    sims = np.ascontiguousarray(sims, dtype=np.float32)
    out = np.empty(len(sims))
    if len(sims):
        _kernels.dual_bound_kernel(sims, out)
    return out


def norm_excess(rows: Any) -> float:
    """``mean_i |x_i|^2 - 1`` of one clip or query ``[n, D]`` (its norm excess)."""
    x = np.asarray(to_numpy(rows), dtype=np.float64)
    return float(np.einsum("ij,ij->", x, x) / len(x) - 1.0)


def block_average_matrix(n: int, m: int) -> np.ndarray:
    """``W [m, n]``: averages a step function on ``n`` equal cells over ``m`` equal blocks of [0, 1]."""
    edges_n = np.arange(n + 1) / n
    edges_m = np.arange(m + 1) / m
    lo = np.maximum(edges_m[:-1, None], edges_n[None, :-1])
    hi = np.minimum(edges_m[1:, None], edges_n[None, 1:])
    return np.maximum(hi - lo, 0.0) * m


def query_quantiles(query: np.ndarray, directions: np.ndarray, m: int) -> np.ndarray:
    """The query's sorted projections ``[n, r]`` averaged onto the clips' ``m`` blocks: ``[m, r]``."""
    values = np.sort(np.asarray(query, dtype=np.float64) @ directions, axis=0)
    if len(values) == m:
        return values
    return block_average_matrix(len(values), m) @ values


def sliced_lower_bound(x: Any, y: Any, directions: np.ndarray) -> float:
    """The sliced refinement for one pair (float64; for tests)."""
    x = np.asarray(to_numpy(x), dtype=np.float64)
    y = np.asarray(to_numpy(y), dtype=np.float64)
    u = np.asarray(directions, dtype=np.float64)
    diff = x.mean(0) - y.mean(0)
    perp = float(diff @ diff - np.sum((diff @ u) ** 2))
    qy = np.sort(y @ u, axis=0)
    qx = query_quantiles(x, u, len(y))
    return 0.5 * (max(perp, 0.0) + float(np.sum((qx - qy) ** 2)) / len(y))
