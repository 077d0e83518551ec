"""The one-pass centroid distances and the selection the certified search starts from."""

from __future__ import annotations

import numpy as np
import pytest
from retrieval_fixtures import unit_rows

from retrieval.index import ClipIndex, ClipInfo
from retrieval.knn import smallest, sq_l2_matrix, squared_norms


@pytest.mark.parametrize("block", [7, 4096])
def test_sq_l2_matrix_matches_float64_within_the_certificates_slack(block):
    rng = np.random.default_rng(0)
    base = unit_rows(rng, 3000, 64) * rng.uniform(0.2, 1.0, (3000, 1)).astype(np.float32)
    queries = unit_rows(rng, 5, 64) * 0.7
    got = sq_l2_matrix(queries, base, squared_norms(base), block=block)
    want = ((queries[:, None, :].astype(np.float64) - base[None].astype(np.float64)) ** 2).sum(-1)
    assert got.shape == (5, 3000)
    assert np.abs(got - want).max() < 2e-6  # FLOAT_SLACK (1e-5, on half of d2) covers it


def test_sq_l2_matrix_rejects_mismatched_dimensions():
    with pytest.raises(ValueError, match="must be"):
        sq_l2_matrix(np.zeros((2, 3), np.float32), np.zeros((4, 5), np.float32))


@pytest.mark.parametrize("n,m", [(10, 3), (10, 10), (10, 50), (100_000, 16), (100_000, 1), (5000, 64)])
def test_smallest_equals_a_stable_sort(n, m):
    rng = np.random.default_rng(n + m)
    values = rng.normal(size=n).astype(np.float32)
    want = np.argsort(values, kind="stable")[:m]
    np.testing.assert_array_equal(smallest(values, m), want)


def test_smallest_with_ties_returns_the_smallest_values_ordered_by_index():
    values = np.array([3, 1, 2, 1, 0, 1, 2, 0] * 2000, dtype=np.float32)
    got = smallest(values, 5)
    assert sorted(values[got].tolist()) == values[got].tolist() == [0, 0, 0, 0, 0]
    assert got.tolist() == sorted(got.tolist())  # equal values by index
    assert len(smallest(values, 0)) == 0


def test_index_centroid_distances_follow_adds_and_swap_removals():
    rng = np.random.default_rng(3)
    index = ClipIndex.from_arrays(unit_rows(rng, 700, 12, 16))
    index.add(
        unit_rows(rng, 50, 12, 16), [ClipInfo(key=700 + i, clip_id=f"x{i}", n_frames=12) for i in range(50)]
    )
    index.remove(list(range(0, 700, 4)))
    queries = unit_rows(rng, 3, 16)
    got = index.centroid_sq_distances(queries)
    cen = index.embeddings.mean(axis=1, dtype=np.float64)
    want = ((queries[:, None].astype(np.float64) - cen[None]) ** 2).sum(-1)
    assert got.shape == (3, len(index))
    assert np.abs(got - want).max() < 2e-6
