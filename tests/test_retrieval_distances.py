"""OT and TCC distances against POT and against their definitions."""

from __future__ import annotations

import numpy as np
import ot
import pytest
import torch
from retrieval_fixtures import small_clips, unit_rows

from retrieval.distances import (
    cost_matrices,
    emd_distance,
    sinkhorn_costs,
    sinkhorn_distance,
    sinkhorn_distances,
    tcc_distance,
    tcc_distance_reference,
    tcc_distances,
)


@pytest.mark.parametrize(
    ("reg", "n", "m", "dim"),
    [
        (0.05, 30, 30, 32),
        (0.2, 30, 30, 32),
        (0.05, 12, 45, 16),
        (0.2, 12, 45, 16),
        (0.02, 7, 3, 8),
        (0.05, 7, 3, 8),
    ],
)
def test_ot_equals_pot_sinkhorn2_on_random_pairs(reg, n, m, dim):
    rng = np.random.default_rng(int(reg * 1000) + n + m)
    x = unit_rows(rng, n, dim)
    ys = unit_rows(rng, 6, m, dim)
    ours = sinkhorn_distances(x, ys, reg=reg)
    assert sinkhorn_costs(cost_matrices(x, ys), reg=reg).converged.all()
    a, b = np.full(n, 1 / n), np.full(m, 1 / m)
    for y, d in zip(ys, ours, strict=True):
        cost = 1.0 - x.astype(np.float64) @ y.astype(np.float64).T
        ref = ot.sinkhorn2(a, b, cost, reg, method="sinkhorn_log", stopThr=1e-9, numItermax=200_000)
        assert d == pytest.approx(float(ref), abs=2e-5, rel=1e-4)


def test_ot_on_structured_clips_equals_pot_and_bounds_emd():
    _, clips, _ = small_clips(n=20, dim=32)
    x = clips[0]
    ours = sinkhorn_distances(x, clips)
    for y, d in zip(clips, ours, strict=True):
        cost = 1.0 - x.astype(np.float64) @ y.astype(np.float64).T
        plan = ot.sinkhorn(np.full(30, 1 / 30), np.full(30, 1 / 30), cost, 0.05, method="sinkhorn_stabilized")
        assert d == pytest.approx(float(np.sum(plan * cost)), abs=2e-5)
        # An entropic plan with these marginals cannot beat the exact EMD.
        assert d >= emd_distance(x, y) - 1e-6


def test_batch_equals_pair_by_pair_and_costs_api():
    rng = np.random.default_rng(3)
    x = unit_rows(rng, 10, 8)
    ys = unit_rows(rng, 700, 10, 8)  # several kernel chunks
    batch = sinkhorn_distances(x, ys)
    single = np.array([sinkhorn_distance(x, y) for y in ys[:20]])
    np.testing.assert_allclose(batch[:20], single, atol=1e-9)
    res = sinkhorn_costs(cost_matrices(x, ys[:50]))
    np.testing.assert_allclose(res.distances, batch[:50], atol=2e-6)
    assert res.converged.all()
    assert (res.marginal_error < 1e-6).all()


def test_torch_input_gives_the_same_answer():
    rng = np.random.default_rng(4)
    x = unit_rows(rng, 9, 8)
    ys = unit_rows(rng, 5, 11, 8)
    np.testing.assert_allclose(
        sinkhorn_distances(torch.from_numpy(x), torch.from_numpy(ys)), sinkhorn_distances(x, ys), atol=1e-12
    )


def test_small_reg_still_converges_and_matches_pot():
    rng = np.random.default_rng(5)
    x = unit_rows(rng, 15, 4)
    y = unit_rows(rng, 15, 4)
    cost = 1.0 - x.astype(np.float64) @ y.astype(np.float64).T
    res = sinkhorn_costs(cost[None], reg=0.01, max_iter=100_000)
    ref = ot.sinkhorn2(
        np.full(15, 1 / 15), np.full(15, 1 / 15), cost, 0.01, method="sinkhorn_log", stopThr=1e-9
    )
    assert res.converged[0]
    assert res.distances[0] == pytest.approx(float(ref), abs=1e-5)


def test_reg_below_minimum_is_rejected():
    with pytest.raises(ValueError, match="reg must be"):
        sinkhorn_distances(np.eye(2, 3, dtype=np.float32), np.eye(2, 3, dtype=np.float32)[None], reg=1e-4)


# --- TCC -------------------------------------------------------------------------------------

BETA0 = 1.0 / (1.0 + np.exp(-20.0))  # softmax([0, -||e1 - e2||^2 / 0.1]) = softmax([0, -20])
BETA1 = 1.0 - BETA0


def test_tcc_hand_worked_two_frames_against_one():
    """x = [e1, e2], y = [e1], tau = 0.1, worked by hand.

    x -> y -> x: every soft neighbour is e1; cycling back gives x~ = BETA0 e1 + BETA1 e2
    for both frames: errors 2 BETA1^2 (t=0) and 2 BETA0^2 (t=1), mean BETA0^2 + BETA1^2.
    y -> x -> y: y has one frame, so it always cycles back to itself: error 0.
    """
    x = np.array([[1.0, 0.0], [0.0, 1.0]], dtype=np.float32)
    y = np.array([[1.0, 0.0]], dtype=np.float32)
    expected = BETA0**2 + BETA1**2
    assert tcc_distance(x, y) == pytest.approx(expected, rel=1e-6)
    assert tcc_distance(y, x) == pytest.approx(expected, rel=1e-6)  # symmetric by construction
    # Index units: mean of BETA1^2 and (1 - BETA1)^2 one way, 0 the other.
    assert tcc_distance(x, y, cycle_error="index") == pytest.approx((BETA1**2 + BETA0**2) / 2, rel=1e-6)


def test_tcc_is_zero_for_constant_sequences_and_identical_orthogonal_frames():
    e = np.eye(4, dtype=np.float32)
    assert tcc_distance(np.repeat(e[:1], 5, 0), np.repeat(e[:1], 3, 0)) == pytest.approx(0.0, abs=1e-12)
    # Identical orthonormal frames: each frame cycles back to itself up to exp(-20) leakage.
    assert tcc_distance(e, e) == pytest.approx(0.0, abs=1e-7)


@pytest.mark.parametrize("cycle_error", ["embedding", "index"])
def test_tcc_batched_equals_definition(cycle_error):
    rng = np.random.default_rng(6)
    x = unit_rows(rng, 12, 8)
    ys = unit_rows(rng, 5, 9, 8)
    batched = tcc_distances(x, ys, cycle_error=cycle_error)
    ref = [tcc_distance_reference(x, y, cycle_error=cycle_error) for y in ys]
    np.testing.assert_allclose(batched, ref, rtol=1e-5, atol=1e-6)
    # Non-unit rows too: the kernel uses the Gram matrices, not |x| = 1.
    xs = x * 1.7
    assert tcc_distance(xs, ys[0] * 0.5) == pytest.approx(tcc_distance_reference(xs, ys[0] * 0.5), rel=1e-5)


def test_dual_bound_hand_worked():
    """C = [[1, 2], [3, 4]]: f = (1, 3), g = (0, 1), bound 2 + 0.5 = 2.5 = EMD (every coupling costs 2.5)."""
    from retrieval.distances.bounds import dual_lower_bounds

    sims = 1.0 - np.array([[[1.0, 2.0], [3.0, 4.0]], [[0.0, 1.0], [1.0, 0.0]]], dtype=np.float32)
    np.testing.assert_allclose(dual_lower_bounds(sims), [2.5, 0.0])
    assert dual_lower_bounds(np.empty((0, 3, 3), np.float32)).shape == (0,)


@pytest.mark.parametrize(("n", "m"), [(30, 30), (7, 12), (12, 1)])
def test_dual_bound_never_exceeds_emd_or_sinkhorn(n, m):
    from retrieval.distances.bounds import certified, dual_lower_bounds

    rng = np.random.default_rng(n * 100 + m)
    x = unit_rows(rng, n, 8)
    ys = np.stack([unit_rows(rng, m, 8) for _ in range(40)])
    sims = np.einsum("bjd,id->bji", ys, x)  # [B, m, n], as the search lays them out
    bounds = dual_lower_bounds(sims)
    emd = np.array([emd_distance(x, y) for y in ys])
    assert np.all(bounds <= emd + 1e-6)  # float32 costs against float64 ones: rounding ~1e-7
    assert np.all(certified(bounds, 1e-6) <= sinkhorn_distances(x, ys, tol=1e-6))
    assert np.mean(bounds) > 0.5 * np.mean(emd)  # and it is not trivially loose
