r"""Temporal cycle-consistency (TCC) distance between embedding sequences.

For :math:`x \in \mathbb{R}^{n \times D}` (robot) and :math:`y \in \mathbb{R}^{m \times D}`
(demonstrator), temperature :math:`\tau` (0.1), and the TCC similarity
:math:`s(p, q) = -\lVert p - q \rVert^2`:

.. math::
    \alpha_{tj} = \mathrm{softmax}_j\, s(x_t, y_j) / \tau, \qquad
    \tilde y_t = \textstyle\sum_j \alpha_{tj}\, y_j \quad \text{(soft nearest neighbour in } y)

.. math::
    \beta_{tk} = \mathrm{softmax}_k\, s(\tilde y_t, x_k) / \tau, \qquad
    \tilde x_t = \textstyle\sum_k \beta_{tk}\, x_k \quad \text{(cycled back to } x)

The cycle-back error of frame :math:`t` is :math:`e_t = \lVert x_t - \tilde x_t \rVert^2`
(``cycle_error="embedding"``, the paper's embedding-space error) or
:math:`e_t = (t - \sum_k \beta_{tk} k)^2` (``cycle_error="index"``, TCC's cycle-back
regression target, in frame units). One direction's error is the mean over its
frames, :math:`E(x \to y \to x) = \frac{1}{n} \sum_t e_t`, and the distance sums both
directions:

.. math::
    d_{\mathrm{TCC}}(x, y) = E(x \to y \to x) + E(y \to x \to y).

Everything is computed from the cross-similarities :math:`\langle x_i, y_j \rangle` and the
two Gram matrices, exactly (no unit-norm shortcut), so it equals the definition
for any rows. There is no lower bound to prune with, so exact TCC retrieval scans
every clip.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from retrieval.distances import _kernels
from retrieval.embeddings import to_numpy
from retrieval.parallel import run_chunks

DEFAULT_TEMPERATURE = 0.1
CycleError = Literal["embedding", "index"]
CHUNK = 128


def check_temperature(temperature: float) -> float:
    temperature = float(temperature)
    if not np.isfinite(temperature) or temperature <= 0:
        raise ValueError(f"temperature must be a positive number, got {temperature}")
    return temperature


def tcc_from_similarities(
    sims: np.ndarray,
    grams_a: np.ndarray,
    gram_b: np.ndarray,
    temperature: float = DEFAULT_TEMPERATURE,
    cycle_error: CycleError = "embedding",
) -> np.ndarray:
    """TCC distances given ``sims[p] = A_p B^T`` ``[P, m, n]``, ``grams_a [P, m, m]`` and ``gram_b [n, n]``."""
    temperature = check_temperature(temperature)
    if cycle_error not in ("embedding", "index"):
        raise ValueError(f"cycle_error must be 'embedding' or 'index', got {cycle_error!r}")
    sims = np.ascontiguousarray(sims, dtype=np.float32)
    grams_a = np.ascontiguousarray(grams_a, dtype=np.float32)
    gram_b = np.ascontiguousarray(gram_b, dtype=np.float32)
    out = np.empty(sims.shape[0])
    index_error = cycle_error == "index"

    def solve(start: int, stop: int) -> None:
        _kernels.tcc_kernel(
            sims[start:stop], grams_a[start:stop], gram_b, temperature, index_error, out[start:stop]
        )

    run_chunks(solve, sims.shape[0], CHUNK)
    return out


def tcc_distances(
    x: Any,
    ys: Any,
    temperature: float = DEFAULT_TEMPERATURE,
    cycle_error: CycleError = "embedding",
) -> np.ndarray:
    """TCC distances from ``x [n, D]`` to each of ``ys [B, m, D]``; float64 ``[B]``."""
    x = np.asarray(to_numpy(x), dtype=np.float32)
    ys = np.asarray(to_numpy(ys), dtype=np.float32)
    if ys.ndim == 2:
        ys = ys[None]
    sims = ys @ x.T  # [B, m, n]
    grams_ys = np.matmul(ys, ys.transpose(0, 2, 1))
    return tcc_from_similarities(sims, grams_ys, x @ x.T, temperature, cycle_error)


def tcc_distance(
    x: Any, y: Any, temperature: float = DEFAULT_TEMPERATURE, cycle_error: CycleError = "embedding"
) -> float:
    return float(tcc_distances(x, np.asarray(to_numpy(y))[None], temperature, cycle_error)[0])


def _softmax(z: np.ndarray) -> np.ndarray:
    z = z - z.max(axis=-1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=-1, keepdims=True)


def _one_direction_reference(src: np.ndarray, dst: np.ndarray, temperature: float, cycle_error: str) -> float:
    errors = []
    for t in range(len(src)):
        alpha = _softmax(-np.sum((src[t] - dst) ** 2, axis=1) / temperature)
        soft_dst = alpha @ dst
        beta = _softmax(-np.sum((soft_dst - src) ** 2, axis=1) / temperature)
        if cycle_error == "index":
            errors.append((t - beta @ np.arange(len(src))) ** 2)
        else:
            errors.append(np.sum((src[t] - beta @ src) ** 2))
    return float(np.mean(errors))


def tcc_distance_reference(
    x: Any, y: Any, temperature: float = DEFAULT_TEMPERATURE, cycle_error: CycleError = "embedding"
) -> float:
    """The definition above, frame by frame in float64 (slow; for tests)."""
    x = np.asarray(to_numpy(x), dtype=np.float64)
    y = np.asarray(to_numpy(y), dtype=np.float64)
    return _one_direction_reference(x, y, temperature, cycle_error) + _one_direction_reference(
        y, x, temperature, cycle_error
    )
