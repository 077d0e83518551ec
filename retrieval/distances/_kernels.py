"""Compiled inner loops (numba, nopython, released GIL).

Each kernel handles a batch of independent small problems serially; callers split
big batches into chunks and run chunks on a thread pool (``retrieval.parallel``),
which keeps the kernels free of any threading layer and safe to call from many
request threads at once. The maths is documented in ``ot.py`` and ``tcc.py``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Scalings beyond this are folded into the log-potentials (Schmitzer's absorption),
# far below float64 overflow.
_ABSORB_AT = 1e100
# Reassociation lets LLVM vectorise the row sums; no-NaN/no-Inf assumptions stay off (inf is used).
_FAST = {"reassoc", "contract", "arcp", "nsz"}


@njit(nogil=True, cache=True, fastmath=_FAST)
def _exp_row(z, halvings, out):  # pragma: no cover - compiled
    """``out = exp(z)`` for ``z <= 0`` in float64, vectorisable (no libm call).

    exp(z) = exp(z / 2^h)^(2^h) with |z / 2^h| <= 0.5, a degree-12 Taylor polynomial
    (relative error < 3e-14) and h squarings (error grows to < 3e-14 * 2^h, e.g. 4e-12
    for reg = 0.05 where h = 7).
    """
    scale = 1.0 / (2.0**halvings)
    for j in range(z.shape[0]):
        y = z[j] * scale
        # Horner with literal coefficients 1/k!: straight-line code, so the j loop vectorises.
        p = 2.08767569878681e-09
        p = p * y + 2.505210838544172e-08
        p = p * y + 2.755731922398589e-07
        p = p * y + 2.7557319223985893e-06
        p = p * y + 2.48015873015873e-05
        p = p * y + 0.0001984126984126984
        p = p * y + 0.001388888888888889
        p = p * y + 0.008333333333333333
        p = p * y + 0.041666666666666664
        p = p * y + 0.16666666666666666
        p = p * y + 0.5
        p = p * y + 1.0
        p = p * y + 1.0
        out[j] = p
    for _ in range(halvings):
        for j in range(z.shape[0]):
            out[j] = out[j] * out[j]


@njit(nogil=True, cache=True, fastmath=_FAST)
def sinkhorn_uniform_kernel(sims, reg, tol, max_iter, dist_out, err_out, iters_out):  # pragma: no cover
    """Entropic OT with uniform marginals for each pair ``p``, cost ``C = 1 - sims[p]`` (float32 ``[B, n, m]``).

    The kernel starts as ``exp((C_min_row - C) / reg)`` (every row holds a 1); the
    iterations run in float64. Writes the transport cost ``<P, C>``, the L1 error of
    the plan's column marginal (the row marginal is exact: rows are updated last) and
    the iterations used.
    """
    n_pairs, n, m = sims.shape
    a = 1.0 / n
    b = 1.0 / m
    kern = np.empty((n, m))
    z = np.empty(m)
    f = np.empty(n)
    g = np.empty(m)
    u = np.empty(n)
    v = np.empty(m)
    ktu = np.empty(m)
    for p in range(n_pairs):
        c = sims[p]
        for i in range(n):
            hi = c[i, 0]
            lo = c[i, 0]
            for j in range(1, m):
                hi = max(hi, c[i, j])
                lo = min(lo, c[i, j])
            f[i] = 1.0 - hi  # min_j C_ij
            u[i] = 1.0
            halvings = 0
            spread = (hi - lo) / reg
            while spread > 0.5:
                spread *= 0.5
                halvings += 1
            for j in range(m):
                z[j] = (c[i, j] - hi) / reg
            _exp_row(z, halvings, kern[i])
        for j in range(m):
            g[j] = 0.0
        for j in range(m):
            ktu[j] = 0.0
        for i in range(n):
            for j in range(m):
                ktu[j] += kern[i, j]
        err = np.inf
        it = 0
        while it < max_iter:
            it += 1
            # Columns, then rows, so the row marginal is exact whenever we stop; ktu = K^T u is
            # then both the error check and the next column update.
            for j in range(m):
                v[j] = b / ktu[j]
            for i in range(n):
                s = 0.0
                for j in range(m):
                    s += kern[i, j] * v[j]
                u[i] = a / s
            for j in range(m):
                ktu[j] = 0.0
            for i in range(n):
                ui = u[i]
                for j in range(m):
                    ktu[j] += kern[i, j] * ui
            err = 0.0
            for j in range(m):
                err += abs(v[j] * ktu[j] - b)
            if err < tol:
                break
            hi = 1.0
            lo = 1.0
            for i in range(n):
                hi = max(hi, u[i])
                lo = min(lo, u[i])
            for j in range(m):
                hi = max(hi, v[j])
                lo = min(lo, v[j])
            if hi > _ABSORB_AT or lo < 1.0 / _ABSORB_AT:
                for i in range(n):
                    f[i] += reg * np.log(u[i])
                    u[i] = 1.0
                for j in range(m):
                    g[j] += reg * np.log(v[j])
                    v[j] = 1.0
                for j in range(m):
                    ktu[j] = 0.0
                for i in range(n):
                    for j in range(m):
                        k = np.exp((f[i] + g[j] - (1.0 - c[i, j])) / reg)
                        kern[i, j] = k
                        ktu[j] += k
        d = 0.0
        for i in range(n):
            s = 0.0
            for j in range(m):
                s += kern[i, j] * v[j] * (1.0 - c[i, j])
            d += u[i] * s
        dist_out[p] = d
        err_out[p] = err
        iters_out[p] = it


@njit(nogil=True, cache=True, fastmath=_FAST)
def dual_bound_kernel(sims, out):  # pragma: no cover - compiled
    """The c-transform dual bound (``bounds.dual_lower_bound``) per pair, ``C = 1 - sims[p]`` (float32 ``[B, n, m]``).

    Both orders (rows first, columns first) in float64; writes the larger.
    """
    n_pairs, n, m = sims.shape
    f = np.empty(n)
    g = np.empty(m)
    for p in range(n_pairs):
        c = sims[p]
        best = -np.inf
        for rows_first in (True, False):
            if rows_first:
                for i in range(n):
                    lo = np.inf
                    for j in range(m):
                        lo = min(lo, 1.0 - c[i, j])
                    f[i] = lo
                for j in range(m):
                    g[j] = np.inf
                for i in range(n):
                    for j in range(m):
                        g[j] = min(g[j], 1.0 - c[i, j] - f[i])
            else:
                for j in range(m):
                    g[j] = np.inf
                for i in range(n):
                    for j in range(m):
                        g[j] = min(g[j], 1.0 - c[i, j])
                for i in range(n):
                    lo = np.inf
                    for j in range(m):
                        lo = min(lo, 1.0 - c[i, j] - g[j])
                    f[i] = lo
            total = 0.0
            for i in range(n):
                total += f[i] / n
            for j in range(m):
                total += g[j] / m
            best = max(best, total)
        out[p] = best


@njit(nogil=True, cache=True, fastmath=_FAST)
def _cycle_error(sim, g_src, g_dst, temperature, index_error):  # pragma: no cover - compiled
    """Mean cycle-back error src -> dst -> src for one pair.

    ``sim[t, j] = <src_t, dst_j>``, ``g_src``/``g_dst`` the Gram matrices.
    """
    n, m = sim.shape
    alpha = np.empty(m)
    logits = np.empty(n)
    beta = np.empty(n)
    total = 0.0
    for t in range(n):
        # alpha_t = softmax_j(-||src_t - dst_j||^2 / tau); the ||src_t||^2 term is constant in j.
        hi = -np.inf
        for j in range(m):
            z = (2.0 * sim[t, j] - g_dst[j, j]) / temperature
            alpha[j] = z
            if z > hi:
                hi = z
        s = 0.0
        for j in range(m):
            alpha[j] = np.exp(alpha[j] - hi)
            s += alpha[j]
        for j in range(m):
            alpha[j] /= s
        # beta_t = softmax_k(-||z_t - src_k||^2 / tau), z_t = sum_j alpha_j dst_j, <z_t, src_k> = sum_j alpha_j sim[k, j].
        hi = -np.inf
        for k in range(n):
            dot = 0.0
            for j in range(m):
                dot += alpha[j] * sim[k, j]
            z = (2.0 * dot - g_src[k, k]) / temperature
            logits[k] = z
            if z > hi:
                hi = z
        s = 0.0
        for k in range(n):
            beta[k] = np.exp(logits[k] - hi)
            s += beta[k]
        for k in range(n):
            beta[k] /= s
        if index_error:
            mu = 0.0
            for k in range(n):
                mu += beta[k] * k
            total += (t - mu) ** 2
        else:
            # ||src_t - sum_k beta_k src_k||^2 = G_tt - 2 sum_k beta_k G_tk + beta^T G beta
            cross = 0.0
            quad = 0.0
            for k in range(n):
                cross += beta[k] * g_src[t, k]
                row = 0.0
                for q in range(n):
                    row += beta[q] * g_src[k, q]
                quad += beta[k] * row
            total += g_src[t, t] - 2.0 * cross + quad
    return total / n


@njit(nogil=True, cache=True, fastmath=_FAST)
def tcc_kernel(sim, grams_a, gram_b, temperature, index_error, out):  # pragma: no cover - compiled
    """TCC distance per pair: ``sim[p] = A_p B^T`` (float32 ``[P, p, q]``), Grams ``grams_a[p]`` and ``gram_b``.

    The distance is symmetric, so which side is the query does not matter.
    """
    gb = gram_b.astype(np.float64)
    for p in range(sim.shape[0]):
        s = sim[p].astype(np.float64)
        ga = grams_a[p].astype(np.float64)
        out[p] = _cycle_error(s, ga, gb, temperature, index_error) + _cycle_error(
            s.T.copy(), gb, ga, temperature, index_error
        )


@njit(nogil=True, cache=True, fastmath=_FAST)
def sliced_bound_kernel(
    sorted_proj, centroid_proj, slots, q_quant, q_centroid, centroid_d2, out
):  # pragma: no cover - compiled
    """The sliced lower bound (``bounds``) for the clips at ``slots``, gathered in place.

    ``sorted_proj [N, m, r]`` and ``centroid_proj [N, r]`` are the index's float32 sketches,
    ``q_quant [m, r]`` and ``q_centroid [r]`` the query's (float64), ``centroid_d2`` the
    squared centroid distances FAISS returned. Sums run in float64; one pass over each
    clip's sketch, no temporaries (the numpy form copied ~4 KB per clip twice).
    """
    m, r = q_quant.shape
    for i in range(slots.shape[0]):
        s = slots[i]
        along = 0.0
        for k in range(r):
            d = centroid_proj[s, k] - q_centroid[k]
            along += d * d
        sliced = 0.0
        for t in range(m):
            for k in range(r):
                d = sorted_proj[s, t, k] - q_quant[t, k]
                sliced += d * d
        perp = centroid_d2[i] - along
        if perp < 0.0:
            perp = 0.0
        out[i] = 0.5 * (perp + sliced / m)
