"""Alignment diagnostics: are the two embodiments in one space, or side by side?

Retrieval accuracy says whether OT finds the right clip; these say why it does or does
not. All are pure functions of unit embeddings (numpy arrays):

* ``knn_purity(a, b, k)``: over a balanced set of ``n`` frames of each embodiment, the share
  of a frame's ``k`` nearest neighbours (cosine, itself excluded) from its own embodiment.
  0.5 is a mixed space; 1.0 two separate clouds.
* ``prototype_overlap(a, b, prototypes)``: ``sum_k min(h_a(k), h_b(k))`` of the two
  embodiments' histograms of argmax prototype (``z C^T``). 1.0: they use the prototypes
  alike; 0.0: disjoint prototypes (SwAV "solved" per embodiment, no shared skills).
* ``paired_match(robot, demo, window)``: for paired episodes (the same tasks done by both;
  for evaluation only, never for training), the share of robot frames whose nearest
  demonstrator frame, over all paired demonstrator frames, lies in the same episode's
  pair within ``window`` frames of where that robot frame's moment falls there (the same
  task segment, at the same fraction of it). Chance is about ``(2 window + 1) / frames``.
* ``centroid_cosine(a, b)``: the cosine between the two embodiments' mean embeddings: how
  far apart the clouds sit as a whole (1.0: same direction). A policy that only ever read
  one embodiment's embeddings sees the other's as out of distribution when this is low.
* ``prototype_span(z, prototypes)``: the mean share of ``||z||^2`` inside the span of the
  prototypes; SwAV's scores, and so its gradient, only see this part.
* ``linear_probe_r2(x, y)``: how much of ``y`` (e.g. the object joints a task moves) a ridge
  regression on ``x`` explains on held-out rows, per column. The tasks *are* object states,
  so an embedding that explains little of them cannot retrieve by task, however mixed.
"""

from __future__ import annotations

import numpy as np


def _balanced(
    a: np.ndarray, b: np.ndarray, n: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    m = min(n, len(a), len(b))
    return a[rng.choice(len(a), m, replace=False)], b[rng.choice(len(b), m, replace=False)]


def knn_purity(a: np.ndarray, b: np.ndarray, k: int = 10, n: int = 2000, seed: int = 0) -> float:
    """Share of same-embodiment frames among each frame's ``k`` nearest neighbours (balanced sets)."""
    a, b = _balanced(np.asarray(a, np.float32), np.asarray(b, np.float32), n, np.random.default_rng(seed))
    x = np.concatenate([a, b])
    owner = np.r_[np.zeros(len(a), bool), np.ones(len(b), bool)]
    sims = x @ x.T
    np.fill_diagonal(sims, -np.inf)
    near = np.argpartition(-sims, k, axis=1)[:, :k]
    return float(np.mean(owner[near] == owner[:, None]))


def prototype_histogram(z: np.ndarray, prototypes: np.ndarray) -> np.ndarray:
    protos = prototypes / np.linalg.norm(prototypes, axis=1, keepdims=True)
    counts = np.bincount((np.asarray(z) @ protos.T).argmax(1), minlength=len(protos))
    return counts / max(1, counts.sum())


def prototype_overlap(a: np.ndarray, b: np.ndarray, prototypes: np.ndarray) -> float:
    """``sum_k min(h_a(k), h_b(k))`` of the argmax-prototype histograms of two embodiments."""
    return float(np.minimum(prototype_histogram(a, prototypes), prototype_histogram(b, prototypes)).sum())


def centroid_cosine(a: np.ndarray, b: np.ndarray) -> float:
    """Cosine between the mean rows of ``a [N, D]`` and ``b [M, D]``."""
    ma, mb = np.asarray(a, np.float64).mean(0), np.asarray(b, np.float64).mean(0)
    return float(ma @ mb / max(np.linalg.norm(ma) * np.linalg.norm(mb), 1e-12))


def prototype_span(z: np.ndarray, prototypes: np.ndarray) -> float:
    """Mean share of each unit embedding's squared norm inside the span of the prototypes."""
    basis, _ = np.linalg.qr(np.asarray(prototypes, np.float64).T)  # [D, rank]
    z = np.asarray(z, np.float64)
    inside = np.square(z @ basis).sum(1)
    return float(np.mean(inside / np.maximum(np.square(z).sum(1), 1e-12)))


def embodiment_figures(robot: np.ndarray, demo: np.ndarray, prototypes: np.ndarray) -> dict[str, float]:
    """``knn_purity``, ``centroid_cosine``, ``prototype_overlap`` and ``prototype_span`` of two
    embodiments' frames (the figures that need no pairing)."""
    return {
        "knn_purity": knn_purity(robot, demo),
        "centroid_cosine": centroid_cosine(robot, demo),
        "prototype_overlap": prototype_overlap(robot, demo, prototypes),
        "prototype_span": prototype_span(np.concatenate([robot, demo]), prototypes),
    }


def corresponding_frame(t: int, robot_segments, demo_segments) -> int | None:
    """Where robot frame ``t`` falls in the paired demonstrator episode: the same task's segment,
    at the same fraction of it. None when ``t`` lies in no segment the demonstrator also has."""
    demo = {task: (s, e) for task, s, e in demo_segments}
    for task, s, e in robot_segments:
        if s <= t < e and task in demo:
            ds, de = demo[task]
            return ds + (t - s) * max(0, de - ds) // max(1, e - s)
    return None


def paired_match(
    robot: list[tuple[np.ndarray, list]],
    demo: list[tuple[np.ndarray, list]],
    window: int = 8,
    stride: int = 1,
) -> float:
    """Share of robot frames whose nearest demonstrator frame (over every paired episode) is the
    corresponding frame of their own pair, within ``window`` frames.

    ``robot[i]`` and ``demo[i]`` are ``(z [T, D], segments [(task, start, end)])`` of pair ``i``.
    """
    if len(robot) != len(demo) or not robot:
        raise ValueError(
            f"need as many paired demonstrator episodes as robot ones, got {len(robot)}, {len(demo)}"
        )
    bank = np.concatenate([z for z, _ in demo]).astype(np.float32)
    owner = np.concatenate([np.full(len(z), i) for i, (z, _) in enumerate(demo)])
    local = np.concatenate([np.arange(len(z)) for z, _ in demo])
    hits = total = 0
    for i, (z, segments) in enumerate(robot):
        ts = [t for t in range(0, len(z), stride) if corresponding_frame(t, segments, demo[i][1]) is not None]
        if not ts:
            continue
        best = (np.asarray(z[ts], np.float32) @ bank.T).argmax(1)
        for t, j in zip(ts, best, strict=True):
            target = corresponding_frame(t, segments, demo[i][1])
            hits += int(owner[j] == i and abs(int(local[j]) - target) <= window)
            total += 1
    return hits / max(1, total)


def linear_probe_r2(
    x: np.ndarray,
    y: np.ndarray,
    ridge: float = 1e-2,
    holdout: float = 0.5,
    seed: int = 0,
    scored: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Held-out R^2 per column of ``y [N, m]`` of a ridge regression on ``x [N, d]``.

    Rows are shuffled and split (``holdout`` of them scored); the fit minimises
    ``||(x - mu_x) W - (y - mu_y)||^2 + ridge * n_fit * ||W||^2`` on the rest, and each
    column scores ``1 - SSE / SST`` on the held-out rows (1: fully explained, 0: no better
    than their mean, below 0: worse). With ``scored = (x2, y2)`` the fit uses every row of
    ``x`` and the score is on ``x2`` (e.g. a map fit on one embodiment read on the other).
    """
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if scored is None:
        order = np.random.default_rng(seed).permutation(len(x))
        n_fit = len(x) - max(1, int(round(holdout * len(x))))
        x_fit, y_fit, x_test, y_test = x[order[:n_fit]], y[order[:n_fit]], x[order[n_fit:]], y[order[n_fit:]]
    else:
        x_fit, y_fit = x, y
        x_test, y_test = (np.asarray(a, np.float64) for a in scored)
    mx, my = x_fit.mean(0), y_fit.mean(0)
    xc = x_fit - mx
    w = np.linalg.solve(xc.T @ xc + ridge * len(x_fit) * np.eye(x.shape[1]), xc.T @ (y_fit - my))
    residual = ((x_test - mx) @ w + my - y_test) ** 2
    total = ((y_test - y_test.mean(0)) ** 2).sum(0)
    return 1.0 - residual.sum(0) / np.maximum(total, 1e-12)
