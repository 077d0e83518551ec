"""Wasserstein-Procrustes alignment of a demonstrator's whitened cloud onto the robot's."""

from __future__ import annotations

import numpy as np
import pytest

from training.encoder.procrustes import (
    fit_rotation,
    matching_scores,
    procrustes,
    transport_cost,
    wasserstein_procrustes,
    window_descriptors,
)
from training.encoder.whitening import EmbodimentWhitening


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def _rotation(rng: np.random.Generator, dim: int) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(dim, dim)))
    return q * np.sign(np.diag(r))


def _clusters(
    rng: np.random.Generator, n: int, dim: int, k: int = 6, centres: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Unit points around ``k`` centres of unequal weight (so no symmetry hides the rotation)."""
    centres = _unit(rng.normal(size=(k, dim))) if centres is None else centres
    weights = np.arange(1, k + 1) / np.arange(1, k + 1).sum()
    labels = rng.choice(k, size=n, p=weights)
    return _unit(centres[labels] + 0.08 * rng.normal(size=(n, dim))), labels


def test_procrustes_recovers_a_rotation_from_known_correspondences():
    rng = np.random.default_rng(0)
    q = _rotation(rng, 5)
    y = rng.normal(size=(50, 5))
    x = y @ q.T  # x_i = Q y_i
    np.testing.assert_allclose(procrustes(x.T @ (np.eye(50) / 50) @ y), q, atol=1e-8)


def test_unpaired_shuffled_clouds_are_rotated_back_onto_each_other():
    """No correspondences: y is a rotated, reshuffled, resampled copy of x's distribution."""
    rng = np.random.default_rng(1)
    dim = 6
    centres = _unit(rng.normal(size=(6, dim)))
    x, x_labels = _clusters(rng, 400, dim, centres=centres)
    truth = _rotation(rng, dim)
    y_src, y_labels = _clusters(rng, 300, dim, centres=centres)  # a separate draw
    y = y_src @ truth  # rows truth^T y: what the rotation must undo
    fit = fit_rotation(x, y, restarts=4, regs=(0.1, 0.03), iterations=20, seed=0)
    assert len(fit.costs) == 4 and fit.costs[fit.kept] == min(fit.costs)

    # Each rotated y lands next to x points of its own cluster, which the identity does not do.
    def nn_agreement(q: np.ndarray) -> float:
        nearest = np.argmax((y @ q.T) @ x.T, axis=1)
        return float(np.mean(x_labels[nearest] == y_labels))

    assert nn_agreement(fit.rotation) > 0.95
    assert nn_agreement(np.eye(dim)) < 0.6
    assert transport_cost(x, y, fit.rotation, 0.05) < transport_cost(x, y, np.eye(dim), 0.05)
    # Q is orthogonal: unit rows stay unit rows.
    np.testing.assert_allclose(fit.rotation @ fit.rotation.T, np.eye(dim), atol=1e-8)


def test_wasserstein_procrustes_keeps_an_exact_alignment():
    rng = np.random.default_rng(2)
    x, _ = _clusters(rng, 200, 4)
    q = wasserstein_procrustes(x, x.copy(), regs=(0.02,), iterations=5)
    np.testing.assert_allclose(q, np.eye(4), atol=0.05)


def test_window_descriptors_are_unit_means_of_consecutive_rows():
    rng = np.random.default_rng(3)
    videos = [_unit(rng.normal(size=(30, 4))), _unit(rng.normal(size=(5, 4)))]
    d = window_descriptors(videos, 50, 10, rng)
    assert d.shape == (50, 4)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-9)
    # Every descriptor is the normalised mean of some window of a video (or of a whole short one).
    candidates = [videos[0][s : s + 10].mean(0) for s in range(21)] + [videos[1].mean(0)]
    candidates = _unit(np.stack(candidates))
    assert np.allclose(np.max(d @ candidates.T, axis=1), 1.0, atol=1e-9)


def test_bad_input_is_a_clear_error():
    rng = np.random.default_rng(4)
    with pytest.raises(ValueError, match="one D"):
        fit_rotation(rng.normal(size=(10, 3)), rng.normal(size=(10, 4)))
    with pytest.raises(ValueError, match="at least 8"):
        fit_rotation(rng.normal(size=(7, 3)), rng.normal(size=(10, 3)))
    with pytest.raises(ValueError, match="restarts"):
        fit_rotation(rng.normal(size=(10, 3)), rng.normal(size=(10, 3)), restarts=0)
    with pytest.raises(ValueError, match="non-empty"):
        window_descriptors([np.zeros((0, 3))], 4, 2, rng)


def test_whitening_applies_a_rotation_and_saves_it(tmp_path):
    rng = np.random.default_rng(5)
    dim = 4
    q = _rotation(rng, dim)
    plain = EmbodimentWhitening(
        {"robot": np.zeros(dim), "human": np.ones(dim)}, {"robot": np.eye(dim), "human": 2 * np.eye(dim)}
    )
    anchor = _unit(rng.normal(size=(7, dim)))
    rotated = plain.with_rotations({"human": q}, anchor)
    z = rng.normal(size=(9, dim))
    np.testing.assert_allclose(rotated.apply(z, "human"), plain.apply(z, "human") @ q.T, atol=1e-6)
    np.testing.assert_allclose(rotated.apply(z, "robot"), plain.apply(z, "robot"), atol=1e-7)
    np.testing.assert_allclose(np.linalg.norm(rotated.apply(z, "human"), axis=1), 1.0, atol=1e-6)
    loaded = EmbodimentWhitening.load(rotated.save(tmp_path / "w.npz"))
    np.testing.assert_allclose(loaded.apply(z, "human"), rotated.apply(z, "human"), atol=1e-7)
    np.testing.assert_allclose(loaded.anchor, anchor, atol=1e-6)
    assert loaded.rotations is not None and set(loaded.rotations) == {"human"}
    assert EmbodimentWhitening.load(plain.save(tmp_path / "p.npz")).rotations is None


def test_align_needs_whiten():
    from training.encoder.config import preset

    with pytest.raises(ValueError, match="needs whiten"):
        preset("tiny", whiten=False, align=True)


def test_matching_scores_rank_the_true_centroid_matching_first():
    """Centroids y = a rotated, reordered copy of x's: the best-scored matching is that order."""
    rng = np.random.default_rng(5)
    cx = rng.normal(size=(6, 10))
    order = rng.permutation(6)
    truth = _rotation(rng, 10)
    cy = cx[order] @ truth  # cy_k = truth^T cx_order[k]
    perms, scores = matching_scores(cx, cy)
    assert perms.shape == (720, 6) and scores.shape == (720,)
    best = perms[np.argmax(scores)]
    np.testing.assert_array_equal(best, order)
    q = procrustes(cx[best].T @ cy)
    np.testing.assert_allclose(cy @ q.T, cx[order], atol=1e-8)
    # The score is the rotation's fit: sum_k <cx_pi(k), Q cy_k> at the best Q.
    assert scores.max() == pytest.approx(np.sum(cx[order] * (cy @ q.T)))
    with pytest.raises(ValueError, match="centroids"):
        matching_scores(rng.normal(size=(9, 3)), rng.normal(size=(9, 3)))


def test_centroid_matching_starts_escape_the_identity_basin():
    """Seven clusters in 32 dimensions, rotated far from the identity: restarts from the
    identity end in a swapped basin, restarts from centroid matchings find the rotation."""
    rng = np.random.default_rng(0)
    dim, k = 32, 7
    centres = _unit(rng.normal(size=(k, dim)))
    weights = np.arange(1, k + 1) / np.arange(1, k + 1).sum()

    def draw(n: int) -> tuple[np.ndarray, np.ndarray]:
        labels = rng.choice(k, size=n, p=weights)
        return _unit(centres[labels] + 0.15 * rng.normal(size=(n, dim))), labels

    x, x_labels = draw(600)
    y_src, y_labels = draw(500)
    y = y_src @ _rotation(rng, dim)

    def nn_agreement(q: np.ndarray) -> float:
        return float(np.mean(x_labels[np.argmax((y @ q.T) @ x.T, axis=1)] == y_labels))

    plain = fit_rotation(x, y, restarts=3, seed=0)
    matched = fit_rotation(x, y, restarts=3, seed=0, clusters=k)
    assert nn_agreement(plain.rotation) < 0.7
    assert nn_agreement(matched.rotation) > 0.95
    assert matched.costs[matched.kept] < min(plain.costs)
    with pytest.raises(ValueError, match="clusters"):
        fit_rotation(x, y, restarts=2, clusters=9)
