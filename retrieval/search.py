"""Best-clip search for query segments: certified OT, approximate OT, full scans.

All modes take the query segments already resampled (``[S, n, D]``, unit rows) and
an index held for reading, and return one ``SegmentHit`` per segment. Segments run
in parallel on the kernel pool, each single-threaded.

* ``certified_ot``: the squared distances from each segment's centroid to every clip
  centroid, for all segments in one pass over the centroids (``retrieval.knn``), give
  each clip the centroid lower bound (``distances.bounds``). The nearest few clips are
  scored first; every clip whose centroid bound cannot beat that answer is dropped, the
  rest get the tighter sliced bound and are scored in order of it, in growing batches,
  while their bound is below the best distance found. A gathered pair whose dual bound
  (from its costs, ``bounds.dual_lower_bounds``) is already above the best skips
  Sinkhorn. The answer is the exhaustive top-1: every clip not solved has a certified
  bound above it.
* ``approximate_ot``: a fixed number of nearest-centroid candidates is scored. The hit
  says whether the answer happens to be certified anyway (the next bound already
  exceeds it); the share of exact answers is measured in the benchmarks and can be
  audited online (``imagine.RecallMonitor``).
* ``scan``: every clip, OT or TCC, in blocks that share one GEMM for all segments.

Costs are laid out ``[B, m, n]`` (candidate frames first) everywhere, so every path
computes a pair the same way; OT and TCC are symmetric in their two arguments, so
this changes nothing in the maths. Exact ties (duplicate clips) go to the smaller
stable key; distances equal only up to float rounding (~1e-7) may resolve either way.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from retrieval.cancel import charge_ot_work, checkpoint
from retrieval.distances import _kernels
from retrieval.distances.bounds import (
    FLOAT_SLACK,
    certified,
    certified_bound,
    dual_lower_bounds,
    norm_excess,
)
from retrieval.distances.ot import DEFAULT_MAX_ITER, DEFAULT_REG, DEFAULT_TOL, check_reg, solve_sims
from retrieval.distances.tcc import DEFAULT_TEMPERATURE, CycleError, check_temperature, tcc_distances
from retrieval.index import ClipIndex, ClipInfo
from retrieval.knn import smallest
from retrieval.parallel import parallel_map, run_chunks

Metric = Literal["ot", "tcc"]

# Largest [segments, clips] float32 centroid-distance matrix a certified search holds at once
# (4 segments of 1M clips take 16 MB; longer queries are scanned in groups).
SCAN_BYTES = 64 << 20


@dataclass(frozen=True)
class SearchConfig:
    """Knobs of the search; defaults are the service's."""

    reg: float = DEFAULT_REG
    tol: float = DEFAULT_TOL  # Sinkhorn row-marginal L1 tolerance (also used by the certificate)
    max_iter: int = DEFAULT_MAX_ITER
    first_batch: int = 16  # candidates scored in the first round of a certified search
    growth: int = 2  # each later round scores this many times more
    approx_candidates: int = 64  # candidates scored per segment in approximate mode
    temperature: float = DEFAULT_TEMPERATURE  # TCC
    cycle_error: CycleError = "embedding"  # TCC
    scan_block: int = 512  # clips per task (one GEMM for all segments) in full scans
    kernel_chunk: int = 256  # pairs per compiled-kernel call

    def validated(self) -> SearchConfig:
        check_reg(self.reg)
        check_temperature(self.temperature)
        if not (0 < self.tol < 0.1):
            raise ValueError(f"tol must be in (0, 0.1), got {self.tol}")
        if self.first_batch < 1 or self.growth < 1 or self.approx_candidates < 1 or self.max_iter < 1:
            raise ValueError("first_batch, growth, approx_candidates and max_iter must be positive")
        return self

    def with_overrides(self, **overrides: object) -> SearchConfig:
        given = {k: v for k, v in overrides.items() if v is not None}
        return replace(self, **given).validated() if given else self


@dataclass
class SegmentHit:
    slot: int
    distance: float
    candidates_scored: int
    certified: bool  # provably the exhaustive top-1
    unconverged: int = 0  # scored pairs whose Sinkhorn stopped at max_iter
    stats: dict[str, float] = field(default_factory=dict)
    info: ClipInfo | None = None  # set where slot means nothing to the caller (a sharded index)


def _better(d: float, key: int, best_d: float, best_key: int) -> bool:
    """Order by distance, then by the clip's stable key, so exact ties resolve the same in every mode."""
    return d < best_d or (d == best_d and key < best_key)


def _argbest(distances: np.ndarray, keys: np.ndarray) -> int:
    return int(np.lexsort((keys, distances))[0])


def ot_scores(
    index: ClipIndex,
    query: np.ndarray,
    slots: np.ndarray,
    config: SearchConfig,
    prune_above: float = np.inf,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Sinkhorn distances and marginal errors from one query segment ``[n, D]`` to clips at ``slots``.

    A pair whose certified dual bound (``bounds.dual_lower_bounds``, from its costs) is
    above ``prune_above`` is not solved: its distance is reported as inf (it cannot beat
    that value) and it is counted in the third return value. Runs in the calling thread:
    searches parallelise over segments instead.
    """
    charge_ot_work(len(slots) * index.frames_per_clip * len(query))
    return _ot_solve(index, query, slots, config, prune_above)


def _ot_solve(
    index: ClipIndex, query: np.ndarray, slots: np.ndarray, config: SearchConfig, prune_above: float = np.inf
) -> tuple[np.ndarray, np.ndarray, int]:
    cands = index.clip_rows(slots)  # [B, F, D] float32 copy
    n_pairs, frames, dim = cands.shape
    sims = (cands.reshape(n_pairs * frames, dim) @ query.T).reshape(n_pairs, frames, len(query))
    if not np.isfinite(prune_above):
        res = solve_sims(sims, config.reg, config.tol, config.max_iter, parallel=False)
        return res.distances, res.marginal_error, 0
    keep = np.flatnonzero(certified(dual_lower_bounds(sims), config.tol) <= prune_above)
    dist, err = np.full(n_pairs, np.inf), np.zeros(n_pairs)
    if len(keep):
        res = solve_sims(sims[keep], config.reg, config.tol, config.max_iter, parallel=False)
        dist[keep], err[keep] = res.distances, res.marginal_error
    return dist, err, n_pairs - len(keep)


def _centroids(queries: np.ndarray) -> np.ndarray:
    return queries.mean(axis=1, dtype=np.float64).astype(np.float32)


def certified_ot(index: ClipIndex, queries: np.ndarray, config: SearchConfig) -> list[SegmentHit]:
    """Exhaustive-equal top-1 per segment by bound pruning (see module docstring).

    The centroid distances of all segments come from one pass over the centroids
    (``ClipIndex.centroid_sq_distances``); the segments are then scored in parallel on
    the pool, each single-threaded.
    """
    centroids = _centroids(queries)
    group = max(1, SCAN_BYTES // (4 * max(1, len(index))))
    hits: list[SegmentHit] = []
    for g0 in range(0, len(queries), group):
        rows = index.centroid_sq_distances(centroids[g0 : g0 + group])

        def one(s: int, g0: int = g0, rows: np.ndarray = rows) -> SegmentHit:
            return _certified_segment(index, queries[g0 + s], rows[s], config)

        hits += parallel_map(one, len(rows))
    return hits


@dataclass
class _Best:
    """The running answer of one certified search, and what it cost."""

    distance: float = np.inf
    key: int = np.iinfo(np.int64).max
    slot: int = -1
    scored: int = 0  # pairs gathered and given costs
    dual_pruned: int = 0  # of those, skipped by the dual bound before Sinkhorn
    unconverged: int = 0

    def score(self, index: ClipIndex, query: np.ndarray, take: np.ndarray, config: SearchConfig) -> None:
        """Score ``take`` (pairs the dual bound puts above the best so far are not solved)."""
        if not len(take):
            return
        dist, err, pruned = ot_scores(index, query, take, config, prune_above=self.distance)
        keys = index.slot_keys(take)
        i = _argbest(dist, keys)
        if _better(float(dist[i]), int(keys[i]), self.distance, self.key):
            self.distance, self.key, self.slot = float(dist[i]), int(keys[i]), int(take[i])
        self.scored += len(take)
        self.dual_pruned += pruned
        self.unconverged += int((err >= config.tol).sum())


def _certified_segment(
    index: ClipIndex, query: np.ndarray, centroid_d2: np.ndarray, config: SearchConfig
) -> SegmentHit:
    """Score candidates in order of their tightest bound until none left can win.

    ``centroid_d2 [N]`` are the squared centroid distances of every clip. The nearest
    ``first_batch`` are scored first; every other clip whose certified centroid bound is
    above that answer is out for good (the best only decreases). The rest get the
    sliced bound and are scored in its order, in growing batches, while their bound is
    below the best. Invariant when we stop: every clip not scored has a certified bound
    above the best distance.
    """
    best = _Best()
    first = smallest(centroid_d2, config.first_batch)
    best.score(index, query, first, config)
    # certified_bound(d2) <= best  <=>  d2 <= 2 (best + tol + slack) + nu_clip + nu_query, with
    # the largest nu_clip and rounded up, so none that could win is lost.
    nu_query = norm_excess(query)
    limit = 2.0 * (best.distance + config.tol + FLOAT_SLACK) + index.norm_excess_max + nu_query
    limit = np.nextafter(np.float32(limit), np.float32(np.inf))
    cand = np.setdiff1d(np.flatnonzero(centroid_d2 <= limit), first, assume_unique=True)
    cand_d2 = centroid_d2[cand]
    excess = index.norm_excess_of(cand) + nu_query
    bounds = certified_bound(cand_d2, config.tol, norm_excess=excess)
    sliced = index.sliced_bounds(query, cand_d2, cand) if len(cand) else None
    if sliced is not None:
        bounds = np.maximum(bounds, certified(sliced, config.tol, norm_excess=excess))
    order = np.argsort(bounds, kind="stable")
    cand, bounds = cand[order], bounds[order]
    pos, batch = 0, config.first_batch
    while pos < len(cand) and bounds[pos] <= best.distance:
        checkpoint()  # a round can score thousands of clips: stop between rounds if asked
        take = cand[pos : pos + batch]
        take = take[bounds[pos : pos + batch] <= best.distance]
        pos += batch
        batch *= config.growth
        best.score(index, query, take, config)
    return SegmentHit(
        slot=best.slot,
        distance=best.distance,
        candidates_scored=best.scored,
        certified=True,
        unconverged=best.unconverged,
        stats={"bounded": len(cand), "dual_pruned": best.dual_pruned},
    )


def approximate_ot(index: ClipIndex, queries: np.ndarray, config: SearchConfig) -> list[SegmentHit]:
    """Score a fixed number of nearest-centroid candidates per segment (segments in parallel)."""
    n_clips = len(index)
    k = min(n_clips, config.approx_candidates)
    centroids = _centroids(queries)

    def one(s: int) -> SegmentHit:
        d2, slots = index.nearest_centroids(centroids[s : s + 1], min(n_clips, k + 1))
        d2, slots = d2[0], slots[0]
        dist, err, _ = ot_scores(index, queries[s], slots[:k], config)
        keys = index.slot_keys(slots[:k])
        i = _argbest(dist, keys)
        best = float(dist[i])
        unseen_excess = index.norm_excess_max + norm_excess(queries[s])
        return SegmentHit(
            slot=int(slots[i]),
            distance=best,
            candidates_scored=k,
            certified=k >= n_clips
            or bool(certified_bound(d2[k], config.tol, norm_excess=unseen_excess) > best),
            unconverged=int((err >= config.tol).sum()),
        )

    return parallel_map(one, len(queries))


def scan(index: ClipIndex, queries: np.ndarray, metric: Metric, config: SearchConfig) -> list[SegmentHit]:
    """Every clip against every segment: exact OT or TCC by brute force, blockwise on the pool."""
    n_segments = len(queries)
    n_clips = len(index)
    all_dist = np.empty((n_segments, n_clips))
    unconverged = np.zeros((n_segments, max(1, -(-n_clips // config.scan_block))), dtype=np.int64)

    def block(start: int, stop: int) -> None:
        dist, unconv = _score_block(index, queries, start, stop, metric, config)
        all_dist[:, start:stop] = dist
        unconverged[:, start // config.scan_block] = unconv

    run_chunks(block, n_clips, config.scan_block)
    keys = index.slot_keys(np.arange(n_clips))
    hits = []
    for s in range(n_segments):
        i = _argbest(all_dist[s], keys)
        hits.append(
            SegmentHit(
                slot=i,
                distance=float(all_dist[s, i]),
                candidates_scored=n_clips,
                certified=True,
                unconverged=int(unconverged[s].sum()),
            )
        )
    return hits


def _score_block(
    index: ClipIndex, queries: np.ndarray, start: int, stop: int, metric: Metric, config: SearchConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Distances ``[S, stop - start]`` from every segment to clips ``start:stop``, in the calling thread."""
    n_segments, n, dim = queries.shape
    block = index.clip_block(start, stop)
    b, frames = len(block), index.frames_per_clip
    flat_queries = np.ascontiguousarray(queries.reshape(n_segments * n, dim), dtype=np.float32)
    # One GEMM for all segments: [b * F, S * n].
    sims = (block.reshape(b * frames, dim) @ flat_queries.T).reshape(b, frames, n_segments, n)
    grams_c = np.matmul(block, block.transpose(0, 2, 1)) if metric == "tcc" else None
    out = np.empty((n_segments, b))
    unconverged = np.zeros(n_segments, dtype=np.int64)
    for s in range(n_segments):
        seg = np.ascontiguousarray(sims[:, :, s, :])
        if metric == "ot":
            res = solve_sims(seg, config.reg, config.tol, config.max_iter, parallel=False)
            out[s] = res.distances
            unconverged[s] = int((~res.converged).sum())
        else:
            out[s] = _tcc_block(seg, grams_c, queries[s] @ queries[s].T, config)
    return out, unconverged


def scan_distances(index: ClipIndex, query: np.ndarray, metric: Metric, config: SearchConfig) -> np.ndarray:
    """Distances from one segment to every clip, slot order (for tests and benchmarks)."""
    out = np.empty(len(index))

    def block(start: int, stop: int) -> None:
        out[start:stop] = _score_block(index, query[None], start, stop, metric, config)[0][0]

    run_chunks(block, len(index), config.scan_block)
    return out


def _tcc_block(sims: np.ndarray, grams_c: np.ndarray, gram_q: np.ndarray, config: SearchConfig) -> np.ndarray:
    out = np.empty(len(sims))
    _kernels.tcc_kernel(
        np.ascontiguousarray(sims, dtype=np.float32),
        np.ascontiguousarray(grams_c, dtype=np.float32),
        np.ascontiguousarray(gram_q, dtype=np.float32),
        config.temperature,
        config.cycle_error == "index",
        out,
    )
    return out


def search_index(
    index: ClipIndex, queries: np.ndarray, metric: Metric, exact: bool, config: SearchConfig
) -> list[SegmentHit]:
    """The best clip per segment in ``metric``, certified-exact or approximate (index held for reading).

    Each winner's distance is then recomputed on its own (``pair_distance``): a pair scored
    inside a batch can differ in the last bits (~1e-9) with the batch's GEMM blocking, and
    the reported distance should not depend on which other clips were scored beside it
    (a sharded index scores other batches and must report the same number).
    """
    if metric == "ot":
        hits = certified_ot(index, queries, config) if exact else approximate_ot(index, queries, config)
    elif exact:
        hits = scan(index, queries, "tcc", config)
    else:
        hits = approximate_tcc(index, queries, config)
    for query, hit in zip(queries, hits, strict=True):
        hit.distance = pair_distance(index, query, hit.slot, metric, config)
    return hits


def pair_distance(
    index: ClipIndex, query: np.ndarray, slot: int, metric: Metric, config: SearchConfig
) -> float:
    """The distance from one segment to the clip at ``slot``, computed alone (a batch of one)."""
    if metric == "ot":
        return float(_ot_solve(index, query, np.array([slot]), config)[0][0])  # not charged: one pair
    clip = index.clip_rows(np.array([slot]))
    return float(tcc_distances(query, clip, config.temperature, config.cycle_error)[0])


def approximate_tcc(index: ClipIndex, queries: np.ndarray, config: SearchConfig) -> list[SegmentHit]:
    """TCC over a fixed number of nearest-centroid candidates per segment (no bound exists for TCC)."""
    k = min(len(index), config.approx_candidates)
    centroids = queries.mean(axis=1, dtype=np.float64).astype(np.float32)
    _, slots_all = index.nearest_centroids(centroids, k)
    hits = []
    for query, slots in zip(queries, slots_all, strict=True):
        checkpoint()
        dist = tcc_distances(query, index.clip_rows(slots), config.temperature, config.cycle_error)
        keys = index.slot_keys(slots)
        i = int(np.lexsort((keys, dist))[0])
        hits.append(
            SegmentHit(slot=int(slots[i]), distance=float(dist[i]), candidates_scored=k, certified=False)
        )
    return hits
