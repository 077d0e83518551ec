"""The lower bounds hold: centroid <= sliced <= EMD <= Sinkhorn, and the certified form under loose tolerances."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from retrieval.distances import centroid_lower_bound, certified_bound, emd_distance, sinkhorn_costs
from retrieval.distances.bounds import block_average_matrix, certified, sliced_lower_bound


def _unit(seed: int, n: int, dim: int, spread: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = rng.standard_normal(dim)
    x = base + spread * rng.standard_normal((n, dim))
    return (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(np.float32)


pairs = st.tuples(
    st.integers(0, 2**31 - 1),
    st.integers(1, 12),  # n
    st.integers(1, 12),  # m
    st.integers(2, 10),  # dim
    st.floats(0.05, 3.0),  # spread around a common direction (small = near-duplicates)
    st.floats(0.05, 3.0),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(pairs)
def test_centroid_and_sliced_bounds_never_exceed_emd(params):
    seed, n, m, dim, sx, sy = params
    x = _unit(seed, n, dim, sx)
    y = _unit(seed + 1, m, dim, sy)
    emd = emd_distance(x, y)
    lb = centroid_lower_bound(x, y)
    rng = np.random.default_rng(seed)
    u, _ = np.linalg.qr(rng.standard_normal((dim, rng.integers(1, dim + 1))))
    sliced = sliced_lower_bound(x, y, u)
    # 1 - <x, y> = ||x - y||^2 / 2 holds up to the float32 rounding of |x| = 1 (~1e-7).
    assert lb <= emd + 1e-6
    assert sliced <= emd + 1e-6
    assert sliced >= lb - 1e-9  # the refinement only adds


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(pairs, st.sampled_from([1e-1, 1e-2, 1e-3, 1e-6]))
def test_certified_bound_holds_for_loosely_converged_sinkhorn(params, tol):
    """Even when Sinkhorn stops early (row marginal off by up to tol), the certified bound stays below."""
    seed, n, m, dim, sx, sy = params
    x = _unit(seed, n, dim, sx)
    y = _unit(seed + 1, m, dim, sy)
    res = sinkhorn_costs((1.0 - x @ y.T)[None], reg=0.05, tol=tol)
    d2 = float(np.sum((x.mean(0, dtype=np.float64) - y.mean(0, dtype=np.float64)) ** 2))
    rng = np.random.default_rng(seed)
    u, _ = np.linalg.qr(rng.standard_normal((dim, 1)))
    if res.converged[0]:
        assert certified_bound(d2, tol) <= res.distances[0]
        assert certified(sliced_lower_bound(x, y, u), tol) <= res.distances[0]


def test_block_average_rows_are_averages():
    w = block_average_matrix(7, 3)
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    np.testing.assert_allclose(block_average_matrix(5, 5), np.eye(5))


def test_index_sliced_bounds_match_the_float64_reference():
    """The index's compiled, gathered form equals ``sliced_lower_bound`` and stays below the EMD."""
    from retrieval.index import SKETCH_FIT_AT, ClipIndex

    dim, frames = 16, 10
    clips = np.stack([_unit(s, frames, dim, 0.8) for s in range(SKETCH_FIT_AT + 40)])
    index = ClipIndex.from_arrays(clips, sketch_directions=6)
    assert index.directions is not None
    u = index.directions.astype(np.float64)
    for n_query in (frames, 7, 23):  # equal length, and block-averaged query quantiles
        query = _unit(10_000 + n_query, n_query, dim, 0.8)
        slots = np.array([3, 0, len(clips) - 1, 17, 17])  # any order, repeats allowed
        cq = query.mean(axis=0, dtype=np.float64).astype(np.float32)
        d2 = np.sum((index.centroids[slots].astype(np.float64) - cq) ** 2, axis=1)
        with index.lock.read():
            got = index.sliced_bounds(query, d2, slots)
        for value, slot in zip(got, slots, strict=True):
            ref = sliced_lower_bound(query, index.embeddings[slot], u)
            assert value <= ref + 1e-6
            assert value >= ref * (1 - 2e-4) - 1e-6
            assert value <= emd_distance(query, index.embeddings[slot]) + 1e-6
