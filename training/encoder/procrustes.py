r"""Rotate a demonstrator's whitened embeddings onto the robot's, without pairs or labels.

After per-embodiment whitening (``whitening.py``) both clouds have zero mean and identity
covariance, and so any rotation of one of them matches the other's first two moments just
as well: whitening fixes the clouds' scale and offset, not which direction of one is which
direction of the other. This module picks that rotation by Wasserstein-Procrustes (Grave,
Joulin & Berthet 2019, the unsupervised alignment of word embeddings across languages):

.. math::
    \min_{Q \in O(D)} \; \min_{P \in U(a, b)} \; \langle P, M(Q) \rangle - \varepsilon H(P),
    \qquad M(Q)_{ij} = 1 - \langle x_i, Q y_j \rangle,

over descriptors :math:`x_i` of the robot's videos and :math:`y_j` of the demonstrator's,
each the renormalised mean of ``window`` consecutive whitened frames (a stretch of a task:
single frames hold the agent's pose more than the scene's progress; measured in
docs/BENCHMARKS.md). It alternates an entropic OT plan :math:`P` (Sinkhorn, POT) for the
current :math:`Q` with the orthogonal Procrustes solution for the current plan,

.. math::
    Q = U V^\top, \qquad U \Sigma V^\top = X^\top P Y,

annealing :math:`\varepsilon` over ``regs``. The problem is not convex and its local optima
differ by whole-task swaps, so it is solved ``restarts`` times and the rotation with the
lowest transport cost on one held-out set, the same for every restart, is kept (measured,
docs/BENCHMARKS.md: the restarts' retrieval accuracy ranges over 0.1-0.8 on sphere-medium;
the held-out cost ranked them on some encoders and not on others, so a fit is a draw).

Where the restarts start: from the identity, each on a different random subset of the
descriptors, or (``clusters`` = K > 0) from the matchings of the two clouds' K k-means
centroids :math:`c^x_k, c^y_k` that a rotation fits best. A one-to-one matching
:math:`\pi` is scored by the best rotation's fit,

.. math::
    s(\pi) = \max_{Q \in O(D)} \sum_k \langle c^x_{\pi(k)}, Q c^y_k \rangle
            = \big\| \textstyle\sum_k c^x_{\pi(k)} {c^y_k}^\top \big\|_*,

the nuclear norm of a rank-K matrix, computed from K x K factors; all K! matchings are
scored exactly, a global search over whole-cluster swaps that the local alternation cannot
make, and the best ``restarts - 1`` of them start the alternation beside the identity.
Measured (docs/BENCHMARKS.md): on real encoders these starts reach *lower* held-out costs
than the identity's and far worse retrieval, so the transport cost does not single out the
right rotation; ``EncoderConfig.align`` starts every restart from the identity, and the
matchings stay a research instrument (``benchmarks/rotation_draws.py --clusters``).

The robot is the anchor (its rotation is the identity); a demonstrator's rotation is applied
after its whitening. Rotations keep unit rows unit, so OT and TCC costs and the certified
retrieval bounds stay as they are. Not in the reference implementation:
``EncoderConfig.align`` switches it on.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import ot
from scipy.cluster.vq import kmeans2
from tqdm.auto import trange

# Sinkhorn's budget per plan: a plan within 1e-6 of its marginals is as good a Procrustes target
# as an exact one, and unconverged plans at the cap are still usable ones.
SINKHORN_ITERATIONS = 500
SINKHORN_TOLERANCE = 1e-6
# K! matchings are scored exhaustively: 8! = 40,320 K x K singular-value problems take ~1 s.
MAX_CLUSTERS = 8
KMEANS_INITS = 5


@dataclass(frozen=True)
class RotationFit:
    """The kept rotation ``[D, D]`` (demonstrator -> anchor: ``y -> Q y``), every restart's
    held-out transport cost (``costs[kept]`` is the lowest) and every restart's rotation."""

    rotation: np.ndarray
    costs: list[float]
    kept: int
    rotations: list[np.ndarray]


def window_descriptors(
    videos: Sequence[np.ndarray], count: int, window: int, rng: np.random.Generator
) -> np.ndarray:
    """``count`` unit descriptors ``[count, D]``: a random video, a random start, the mean of
    ``window`` consecutive rows (a video shorter than ``window`` gives its whole mean)."""
    videos = [np.asarray(v, dtype=np.float64) for v in videos if len(v)]
    if not videos:
        raise ValueError("alignment needs at least one non-empty video")
    out = np.empty((count, videos[0].shape[1]))
    for i, k in enumerate(rng.integers(len(videos), size=count)):
        z = videos[k]
        start = rng.integers(max(1, len(z) - window + 1))
        out[i] = z[start : start + window].mean(0)
    norms = np.linalg.norm(out, axis=1, keepdims=True)
    return out / np.maximum(norms, 1e-12)


def procrustes(cross: np.ndarray) -> np.ndarray:
    """The orthogonal ``Q`` maximising ``tr(Q^T C)`` for ``C = X^T P Y``: the polar factor ``U V^T``."""
    u, _, vt = np.linalg.svd(cross)
    return u @ vt


def transport_cost(x: np.ndarray, y: np.ndarray, rotation: np.ndarray, reg: float) -> float:
    """Entropic OT cost between ``x`` and ``Q y`` under uniform weights, cost ``1 - <x, Q y>``."""
    cost = 1.0 - x @ (y @ rotation.T).T
    a, b = np.full(len(x), 1.0 / len(x)), np.full(len(y), 1.0 / len(y))
    return float(
        ot.sinkhorn2(a, b, cost, reg, numItermax=SINKHORN_ITERATIONS, stopThr=SINKHORN_TOLERANCE, warn=False)
    )


def wasserstein_procrustes(
    x: np.ndarray,
    y: np.ndarray,
    regs: Sequence[float] = (0.1, 0.05),
    iterations: int = 10,
    rotation: np.ndarray | None = None,
) -> np.ndarray:
    """The rotation ``Q`` (``[D, D]``) that carries descriptors ``y`` onto ``x``, from ``rotation``
    (default: the identity), by alternating Sinkhorn plans and Procrustes for each ``reg``."""
    q = np.eye(x.shape[1]) if rotation is None else rotation
    a, b = np.full(len(x), 1.0 / len(x)), np.full(len(y), 1.0 / len(y))
    for reg in regs:
        warm = None  # each plan starts from the last one's scalings: Q moves little per step
        for _ in range(iterations):
            plan, log = ot.sinkhorn(
                a,
                b,
                1.0 - x @ (y @ q.T).T,
                reg,
                numItermax=SINKHORN_ITERATIONS,
                stopThr=SINKHORN_TOLERANCE,
                warmstart=warm,
                log=True,
                warn=False,
            )
            warm = (np.log(np.maximum(log["u"], 1e-300)), np.log(np.maximum(log["v"], 1e-300)))
            q = procrustes(x.T @ plan @ y)
    return q


def kmeans_centroids(z: np.ndarray, clusters: int, rng: np.random.Generator) -> np.ndarray:
    """``[clusters, D]`` centroids of ``z``: the lowest-inertia of ``KMEANS_INITS`` k-means++ runs."""
    best, best_inertia = None, np.inf
    for _ in range(KMEANS_INITS):
        centroids, labels = kmeans2(z, clusters, minit="++", seed=rng)
        inertia = float(((z - centroids[labels]) ** 2).sum())
        if inertia < best_inertia:
            best, best_inertia = centroids, inertia
    return best


def matching_scores(cx: np.ndarray, cy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every one-to-one matching ``pi`` ([K!, K]: y's centroid k goes to x's ``pi[k]``) of the
    centroids ``cx``, ``cy`` ([K, D]) and its score ``||cx[pi]^T cy||_*`` ([K!])."""
    k = len(cx)
    if len(cy) != k or not 1 <= k <= MAX_CLUSTERS:
        raise ValueError(f"need 1-{MAX_CLUSTERS} centroids per side, got {len(cx)} and {len(cy)}")
    # cx = ax ux^T with ux [D, K] orthonormal, so ||cx[pi]^T cy||_* = ||ax[pi]^T ay||_*.
    ax, ay = np.linalg.qr(cx.T)[1].T, np.linalg.qr(cy.T)[1].T
    perms = np.array(list(itertools.permutations(range(k))))
    crosses = np.swapaxes(ax[perms], 1, 2) @ ay  # [K!, K, K]
    return perms, np.linalg.svd(crosses, compute_uv=False).sum(-1)


def matching_starts(
    x: np.ndarray, y: np.ndarray, clusters: int, count: int, rng: np.random.Generator
) -> list[np.ndarray]:
    """The rotations (y -> x) of the ``count`` best-scoring centroid matchings (``matching_scores``)."""
    cx, cy = kmeans_centroids(x, clusters, rng), kmeans_centroids(y, clusters, rng)
    perms, scores = matching_scores(cx, cy)
    return [procrustes(cx[perms[i]].T @ cy) for i in np.argsort(-scores)[:count]]


def fit_rotation(
    anchor: np.ndarray,
    other: np.ndarray,
    restarts: int = 4,
    regs: Sequence[float] = (0.1, 0.05),
    iterations: int = 10,
    seed: int = 0,
    held_out: float = 1 / 3,
    clusters: int = 0,
    progress: bool = False,
) -> RotationFit:
    """Rotation of ``other``'s descriptors onto ``anchor``'s (both ``[N, D]`` unit rows).

    A ``held_out`` share of each set is put aside once; each restart fits on a random 3/4 of
    the rest, and is scored on the held-out sets by ``transport_cost`` at the last ``reg``;
    the lowest held-out cost wins. The first restart starts from the identity; with
    ``clusters`` > 0 the others start from the best centroid matchings (``matching_starts``,
    on the fit sets), else from the identity too.
    """
    anchor, other = np.asarray(anchor, np.float64), np.asarray(other, np.float64)
    if anchor.ndim != 2 or other.ndim != 2 or anchor.shape[1] != other.shape[1]:
        raise ValueError(
            f"descriptors must be [N, D] with one D, got {list(anchor.shape)} and {list(other.shape)}"
        )
    if min(len(anchor), len(other)) < 8:
        raise ValueError("alignment needs at least 8 descriptors per embodiment")
    if restarts < 1:
        raise ValueError(f"restarts must be >= 1, got {restarts}")
    if not 0.0 < held_out < 1.0:
        raise ValueError(f"held_out must be within (0, 1), got {held_out}")
    if not 0 <= clusters <= MAX_CLUSTERS:
        raise ValueError(f"clusters must be within 0-{MAX_CLUSTERS}, got {clusters}")
    rng = np.random.default_rng(seed)

    def split(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        order = rng.permutation(len(z))
        cut = max(2, int(round(len(z) * held_out)))
        return z[order[cut:]], z[order[:cut]]

    (fit_a, held_a), (fit_o, held_o) = split(anchor), split(other)
    starts = [np.eye(anchor.shape[1])]
    if clusters and restarts > 1:
        starts += matching_starts(fit_a, fit_o, clusters, restarts - 1, rng)
    starts += [starts[0]] * (restarts - len(starts))
    costs, rotations = [], []
    for r in trange(restarts, desc="align restarts", disable=not progress, leave=False):
        sub_a = fit_a[rng.choice(len(fit_a), max(2, len(fit_a) * 3 // 4), replace=False)]
        sub_o = fit_o[rng.choice(len(fit_o), max(2, len(fit_o) * 3 // 4), replace=False)]
        rotations.append(wasserstein_procrustes(sub_a, sub_o, regs, iterations, starts[r]))
        costs.append(transport_cost(held_a, held_o, rotations[-1], regs[-1]))
    kept = int(np.argmin(costs))
    return RotationFit(rotations[kept], costs, kept, rotations)
