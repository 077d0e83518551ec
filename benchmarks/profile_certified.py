"""Where a certified Imagine-Demo query spends its time, on the synthetic store of ``bench_retrieval``.

Three phases per segment (``retrieval.search``): the distances to every clip centroid
(one scan for all of a query's segments, ``retrieval.knn``),
the sliced lower bounds of the candidates the centroid bound leaves in play, and the
Sinkhorn scoring of those the bounds cannot rule out (gather + cost GEMM + dual bound +
solve; and what widening float16 rows costs, numpy's cast against the compiled one).
Phase times are summed thread time, so the breakdown runs on one kernel thread; the
query wall time is then measured on ``--threads`` (2 on the target machine) to show
how far the segments' parallelism scales. Last, the pairs scored under several
batch schedules (``first_batch``, ``growth``): if those counts match, scoring is
bound-limited and batching is not worth tuning.

    python benchmarks/profile_certified.py --clips 100000 --queries 8 --out runs/profile_certified.json
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections import defaultdict
from pathlib import Path

import numpy as np


def _timed(acc: dict[str, float], name: str, fn):
    def wrapper(*args, **kwargs):
        t = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            acc[name] += time.perf_counter() - t

    return wrapper


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clips", type=int, default=100_000)
    parser.add_argument("--queries", type=int, default=8, help="robot episodes, 4 segments each")
    parser.add_argument("--tasks", type=int, default=16)
    parser.add_argument("--dim", type=int, default=256)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--sketch-directions", type=int, default=32, help="r of the sliced bound")
    parser.add_argument("--out", type=Path, default=Path("runs/profile_certified.json"))
    args = parser.parse_args()
    os.environ["RHYME_THREADS"] = "1"  # the pool is created on first use: the breakdown runs single-threaded

    import retrieval.parallel as parallel
    import retrieval.search as search
    from retrieval.distances.bounds import dual_lower_bounds
    from retrieval.distances.ot import solve_sims
    from retrieval.imagine import prepare_query
    from retrieval.index import ClipIndex
    from retrieval.rows import to_float32
    from retrieval.synthetic import make_clips, make_episodes, make_world

    world = make_world(n_tasks=args.tasks, dim=args.dim, seed=0)
    clips, tasks = make_clips(world, args.clips, n_frames=args.frames, seed=1)
    index = ClipIndex.from_arrays(clips, tasks=tasks, sketch_directions=args.sketch_directions)
    del clips
    episodes, _ = make_episodes(world, args.queries, frames_per_task=60, seed=7)
    queries = [prepare_query(ep, args.dim, 4, args.frames)[0] for ep in episodes]
    n_segments = 4 * len(queries)
    cfg = search.SearchConfig()
    out: dict = {
        "clips": args.clips,
        "sketch_directions": args.sketch_directions,
        "queries": len(queries),
        "segments": n_segments,
    }

    with index.lock.read():
        search.certified_ot(index, queries[0], cfg)  # warm-up: kernels, FAISS
        acc: dict[str, float] = defaultdict(float)
        score_fn = search.ot_scores
        search.ot_scores = _timed(acc, "score", search.ot_scores)
        index.sliced_bounds = _timed(acc, "sliced_bounds", index.sliced_bounds)
        index.centroid_sq_distances = _timed(acc, "centroid_scan", index.centroid_sq_distances)
        t = time.perf_counter()
        hits = [h for q in queries for h in search.certified_ot(index, q, cfg)]
        total = time.perf_counter() - t
        search.ot_scores = score_fn
        del index.sliced_bounds, index.centroid_sq_distances  # back to the class methods
        per_seg = {k: v / n_segments * 1e3 for k, v in acc.items()}
        per_seg["other"] = total / n_segments * 1e3 - sum(per_seg.values())
        scored = np.array([h.candidates_scored for h in hits])
        out["one_thread_ms_per_segment"] = per_seg
        out["one_thread_ms_per_query"] = total / len(queries) * 1e3
        out["pairs_scored_per_segment"] = {"mean": float(scored.mean()), "p50": float(np.median(scored))}
        out["bounded_per_segment_mean"] = float(np.mean([h.stats["bounded"] for h in hits]))

        # Scoring split on one fixed candidate set of the mean size.
        rng = np.random.default_rng(0)
        slots = np.sort(rng.choice(len(index), int(scored.mean()), replace=False))
        query = queries[0][0]

        def best_of(fn, repeat: int = 5) -> float:
            times = []
            for _ in range(repeat):
                t = time.perf_counter()
                fn()
                times.append(time.perf_counter() - t)
            return min(times) * 1e3

        cands = index.embeddings[slots]
        cands16 = cands.astype(np.float16)
        flat = cands.reshape(-1, args.dim)
        sims = (flat @ query.T).reshape(len(slots), args.frames, len(query))
        out["score_split_ms"] = {
            "pairs": len(slots),
            "gather": best_of(lambda: index.embeddings[slots]),
            "cost_gemm": best_of(lambda: flat @ query.T),
            "sinkhorn": best_of(lambda: solve_sims(sims, cfg.reg, cfg.tol, cfg.max_iter, parallel=False)),
            "dual_bound": best_of(lambda: dual_lower_bounds(sims)),
            # A float16 store widens what it gathers: numpy's cast against the compiled one.
            "widen_float16_numpy": best_of(lambda: cands16.astype(np.float32)),
            "widen_float16_compiled": best_of(lambda: to_float32(cands16)),
        }
        out["dual_pruned_per_segment_mean"] = float(np.mean([h.stats["dual_pruned"] for h in hits]))

        # Wall time on more threads: a fresh pool.
        parallel._pool = None
        os.environ["RHYME_THREADS"] = str(args.threads)
        search.certified_ot(index, queries[0], cfg)
        walls = []
        for q in queries:
            t = time.perf_counter()
            search.certified_ot(index, q, cfg)
            walls.append(time.perf_counter() - t)
        out["threads"] = args.threads
        out["wall_ms_per_query_p50"] = float(np.median(walls) * 1e3)
        out["wall_ms_per_segment_p50"] = out["wall_ms_per_query_p50"] / 4
        out["thread_scaling"] = out["one_thread_ms_per_query"] / float(np.mean(walls) * 1e3)

        # The centroid pass alone: FAISS once per segment (k = 8192, the old prefetch) against
        # one scan for all of a query's segments, on one thread and then on --threads.
        centroids = [search._centroids(q) for q in queries]

        def faiss_per_segment(c: np.ndarray) -> None:
            for row in c:
                index.nearest_centroids(row[None], 8192)

        def timed_queries(fn) -> float:
            fn(centroids[0])
            t = time.perf_counter()
            for c in centroids:
                fn(c)
            return (time.perf_counter() - t) / len(centroids) * 1e3

        passes = {}
        for threads in (1, args.threads):
            parallel._pool = None
            os.environ["RHYME_THREADS"] = str(threads)
            passes[f"{threads}_threads"] = {
                "faiss_per_segment_ms_per_query": timed_queries(faiss_per_segment),
                "one_scan_ms_per_query": timed_queries(index.centroid_sq_distances),
            }
        out["centroid_pass"] = passes

        schedules = {}
        for first_batch, growth in ((16, 2), (16, 1), (64, 1), (128, 1)):
            c = search.SearchConfig(first_batch=first_batch, growth=growth)
            got = [h for q in queries for h in search.certified_ot(index, q, c)]
            schedules[f"{first_batch}x{growth}"] = {
                "pairs_scored": int(sum(h.candidates_scored for h in got)),
                "same_answers": [h.slot for h in got] == [h.slot for h in hits],
            }
        out["batch_schedules"] = schedules

    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
