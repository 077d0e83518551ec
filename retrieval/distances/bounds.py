r"""Lower bounds on the OT distance from sequence centroids.

For unit rows, :math:`C_{ij} = 1 - \langle x_i, y_j \rangle = \lVert x_i - y_j \rVert^2 / 2`.
For any :math:`P \ge 0` with total mass 1, row marginal :math:`a'` and column
marginal :math:`b`, Jensen's inequality (the squared norm is convex) gives

.. math::
    \langle P, C \rangle = \tfrac12 \textstyle\sum_{ij} P_{ij} \lVert x_i - y_j \rVert^2
    \ \ge\ \tfrac12 \lVert \textstyle\sum_i a'_i x_i - \sum_j b_j y_j \rVert^2 .

With exact uniform marginals this is :math:`\lVert \bar x - \bar y \rVert^2 / 2`, a bound on
the exact EMD and so on any Sinkhorn plan's cost. Our Sinkhorn plans have an exact
column marginal and a row marginal within ``tol`` in L1 of uniform, so
:math:`\lVert \sum_i a'_i x_i - \bar x \rVert \le \lVert a' - a \rVert_1 \le` ``tol`` and

.. math::
    \langle P, C \rangle \ \ge\ \tfrac12 \max(0,\ \lVert \bar x - \bar y \rVert - \mathrm{tol})^2 .

``certified_bound`` applies that, less ``float_slack`` for float32 rounding in the
FAISS distance, the costs and the unit-norm identity (each of order 1e-6), so a
candidate whose certified bound exceeds the best distance found cannot beat it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from retrieval.embeddings import to_numpy

# float32 rounding in centroid distances, GEMM costs and |x|^2 = 1 is ~1e-6; 10x margin.
FLOAT_SLACK = 1e-5


def centroid(x: Any) -> np.ndarray:
    return np.asarray(to_numpy(x), dtype=np.float64).mean(axis=0)


def centroid_lower_bound(x: Any, y: Any) -> float:
    """``||mean(x) - mean(y)||^2 / 2``: a lower bound on the exact OT cost (unit rows)."""
    diff = centroid(x) - centroid(y)
    return float(diff @ diff) / 2.0


def certified_bound(
    centroid_sq_dist: Any, marginal_tol: float, float_slack: float = FLOAT_SLACK
) -> np.ndarray:
    """Lower bound on a Sinkhorn distance (row-marginal L1 error <= ``marginal_tol``) from ``||x̄-ȳ||^2``."""
    d = np.sqrt(np.maximum(np.asarray(centroid_sq_dist, dtype=np.float64), 0.0))
    return 0.5 * np.maximum(d - marginal_tol, 0.0) ** 2 - float_slack
