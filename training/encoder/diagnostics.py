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
* ``prototype_span(z, prototypes)``: the mean share of ``||z||^2`` inside the span of the
  prototypes; SwAV's scores, and so its gradient, only see this part.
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


def prototype_span(z: np.ndarray, prototypes: np.ndarray) -> float:
    """Mean share of each unit embedding's squared norm inside the span of the prototypes."""
    basis, _ = np.linalg.qr(np.asarray(prototypes, np.float64).T)  # [D, rank]
    z = np.asarray(z, np.float64)
    inside = np.square(z @ basis).sum(1)
    return float(np.mean(inside / np.maximum(np.square(z).sum(1), 1e-12)))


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
