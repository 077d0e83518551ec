"""Retrieval benchmark: Imagine-Demo modes and batched Sinkhorn throughput on synthetic embeddings.

Per store size (structured synthetic clips, ``retrieval.synthetic``):

* reference-style loop: POT ``ot.sinkhorn2`` one pair per call (timed on a capped
  number of pairs, latency extrapolated to the whole store where capped);
* exhaustive batched POT: ``ot.batch.solve_batch`` over every clip (torch);
* exhaustive batched ours: every clip through our kernels (the ground truth for the
  certified mode: same distance);
* certified: FAISS centroid bounds + sliced filter + Sinkhorn, equal to exhaustive;
* approximate: a fixed number of nearest-centroid candidates.

Then the batched solver alone: pairs/s for ours and ``solve_batch`` on the same
30x30 cost matrices in the same run.

    python benchmarks/bench_retrieval.py --sizes 500,10000,100000 --out runs/bench_retrieval.json
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import time
from pathlib import Path

import numpy as np


def _set_threads(n: int) -> None:
    os.environ.setdefault("RHYME_THREADS", str(n))
    import torch

    torch.set_num_threads(n)


def _rss_mb() -> float:
    import psutil

    return psutil.Process().memory_info().rss / 2**20


def _others_cpu_percent(seconds: float = 1.0) -> float:
    """CPU used by other processes during a short window (to flag a busy machine)."""
    import psutil

    me = os.getpid()
    procs = [p for p in psutil.process_iter() if p.pid != me]
    for p in procs:
        with contextlib.suppress(psutil.Error):
            p.cpu_percent(None)
    time.sleep(seconds)
    total = 0.0
    for p in procs:
        with contextlib.suppress(psutil.Error):
            total += p.cpu_percent(None)
    return total


def wait_until_quiet(threshold: float, max_wait: float) -> float:
    """Wait (up to ``max_wait`` s) until other processes use under ``threshold`` % CPU; returns their last use."""
    deadline = time.monotonic() + max_wait
    used = _others_cpu_percent()
    while used > threshold and time.monotonic() < deadline:
        time.sleep(5)
        used = _others_cpu_percent()
    return used


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q)) if values else float("nan")


def pot_batch_distances(sims_or_costs, reg: float, chunk: int = 2000, costs: bool = False) -> np.ndarray:
    """``ot.batch.solve_batch`` (torch backend, log-Sinkhorn, POT's default tol/max_iter): <T, M> per pair."""
    import torch
    from ot.batch import solve_batch

    out = []
    for start in range(0, len(sims_or_costs), chunk):
        block = torch.from_numpy(np.ascontiguousarray(sims_or_costs[start : start + chunk]))
        cost = block if costs else 1.0 - block
        res = solve_batch(cost, reg=reg, grad="detach")
        out.append(res.value_linear.numpy())
    return np.concatenate(out)


def pot_exhaustive(index, query: np.ndarray, reg: float) -> tuple[int, float]:
    """Exhaustive batched POT for one segment: cost matrices by GEMM, then solve_batch."""
    emb = index.embeddings
    dists = []
    for start in range(0, len(emb), 2000):
        block = emb[start : start + 2000]
        sims = (block.reshape(-1, block.shape[-1]) @ query.T).reshape(len(block), block.shape[1], len(query))
        dists.append(pot_batch_distances(sims, reg))
    d = np.concatenate(dists)
    i = int(np.argmin(d))
    return i, float(d[i])


def reference_loop_rate(index, query: np.ndarray, reg: float, max_pairs: int) -> tuple[float, int | None]:
    """POT ot.sinkhorn2 one pair per call; returns pairs/s and the argmin slot if the whole store ran."""
    import ot

    emb = index.embeddings
    n = min(len(emb), max_pairs)
    a = np.full(len(query), 1.0 / len(query))
    b = np.full(emb.shape[1], 1.0 / emb.shape[1])
    q64 = query.astype(np.float64)
    t0 = time.perf_counter()
    d = np.empty(n)
    for i in range(n):
        cost = 1.0 - q64 @ emb[i].astype(np.float64).T
        d[i] = float(ot.sinkhorn2(a, b, cost, reg))
    rate = n / (time.perf_counter() - t0)
    return rate, (int(np.argmin(d)) if n == len(emb) else None)


def bench_size(n_clips: int, args: argparse.Namespace) -> dict:
    from tqdm import tqdm

    from retrieval.imagine import prepare_query
    from retrieval.index import ClipIndex
    from retrieval.search import SearchConfig, approximate_ot, certified_ot, scan
    from retrieval.synthetic import make_clips, make_episodes, make_world

    world = make_world(n_tasks=args.tasks, dim=args.dim, seed=0)
    t0 = time.perf_counter()
    rss0 = _rss_mb()
    clips, tasks = make_clips(world, n_clips, n_frames=args.frames, seed=1)
    t_gen = time.perf_counter() - t0
    t0 = time.perf_counter()
    index = ClipIndex.from_arrays(clips, tasks=tasks)
    t_index = time.perf_counter() - t0
    del clips
    rss = _rss_mb()
    episodes, task_lists = make_episodes(world, args.queries, frames_per_task=60, seed=7)
    queries = [prepare_query(ep, args.dim, 4, args.frames)[0] for ep in episodes]
    cfg = SearchConfig(reg=args.reg)
    out: dict = {
        "clips": n_clips,
        "generate_s": t_gen,
        "index_build_s": t_index,
        "index_mb": index.nbytes() / 2**20,
        "rss_mb": rss,
        "rss_growth_mb": rss - rss0,
    }
    with index.lock.read():
        certified_ot(index, queries[0], cfg)  # warm-up (kernel load, FAISS)
        lat: dict[str, list[float]] = {"certified": [], "approx64": [], "approx256": []}
        scored: dict[str, list[int]] = {"certified": [], "approx64": [], "approx256": []}
        answers: dict[str, list[int]] = {"certified": [], "approx64": [], "approx256": []}
        task_ok = []
        for q, want in tqdm(list(zip(queries, task_lists, strict=True)), desc=f"{n_clips} certified/approx"):
            for name, fn in (
                ("certified", lambda q=q: certified_ot(index, q, cfg)),
                (
                    "approx64",
                    lambda q=q: approximate_ot(index, q, SearchConfig(reg=args.reg, approx_candidates=64)),
                ),
                (
                    "approx256",
                    lambda q=q: approximate_ot(index, q, SearchConfig(reg=args.reg, approx_candidates=256)),
                ),
            ):
                t = time.perf_counter()
                hits = fn()
                lat[name].append(time.perf_counter() - t)
                scored[name] += [h.candidates_scored for h in hits]
                answers[name] += [h.slot for h in hits]
            task_ok += [
                index.info(s).task == str(w) for s, w in zip(answers["certified"][-4:], want, strict=True)
            ]
        # Exhaustive (ours) on the first queries: ground truth for certified and approximate.
        n_truth = max(
            1, min(len(queries), args.exhaustive_queries, args.exhaustive_pair_budget // (4 * n_clips))
        )
        truth, lat_scan = [], []
        for q in tqdm(queries[:n_truth], desc=f"{n_clips} exhaustive ours"):
            t = time.perf_counter()
            hits = scan(index, q, "ot", cfg)
            lat_scan.append(time.perf_counter() - t)
            truth += [h.slot for h in hits]
        # Exhaustive batched POT on some segments.
        n_pot = max(1, min(4 * n_truth, args.pot_segments, args.pot_pair_budget // n_clips))
        pot_answers, lat_pot = [], []
        flat_segments = [seg for q in queries[:n_truth] for seg in q][:n_pot]
        for seg in tqdm(flat_segments, desc=f"{n_clips} exhaustive POT"):
            t = time.perf_counter()
            pot_answers.append(pot_exhaustive(index, seg, args.reg)[0])
            lat_pot.append(time.perf_counter() - t)
        # Reference-style loop, one pair per call.
        ref_rate, ref_answer = reference_loop_rate(index, queries[0][0], args.reg, args.ref_loop_pairs)
        tcc_lat = []
        if n_clips <= args.tcc_max_clips:
            for q in queries[:2]:
                t = time.perf_counter()
                scan(index, q, "tcc", cfg)
                tcc_lat.append(time.perf_counter() - t)

    def agree(name: str, ref: list[int]) -> float:
        return float(np.mean([a == b for a, b in zip(answers[name], ref, strict=False)]))

    seg = 4
    out["modes"] = {
        name: {
            "query_p50_ms": 1e3 * _pct(lat[name], 50),
            "query_p95_ms": 1e3 * _pct(lat[name], 95),
            "segment_p50_ms": 1e3 * _pct(lat[name], 50) / seg,
            "pairs_scored_mean": float(np.mean(scored[name])),
            "pairs_scored_max": int(np.max(scored[name])),
            "top1_agreement_vs_exhaustive_ours": agree(name, truth),
            "top1_agreement_vs_exhaustive_pot": agree(name, pot_answers),
        }
        for name in lat
    }
    out["certified_task_accuracy"] = float(np.mean(task_ok))
    out["exhaustive_ours"] = {
        "query_p50_ms": 1e3 * _pct(lat_scan, 50),
        "segment_p50_ms": 1e3 * _pct(lat_scan, 50) / seg,
        "pairs_per_segment": n_clips,
        "queries": n_truth,
    }
    out["exhaustive_pot"] = {
        "segment_p50_ms": 1e3 * _pct(lat_pot, 50),
        "segments": len(lat_pot),
        "top1_agreement_with_exhaustive_ours": float(
            np.mean([a == b for a, b in zip(pot_answers, truth, strict=False)])
        ),
    }
    out["reference_loop"] = {
        "pairs_per_s": ref_rate,
        "segment_ms_extrapolated": 1e3 * n_clips / ref_rate,
        "measured_pairs": min(n_clips, args.ref_loop_pairs),
        "top1_agrees_with_exhaustive_ours": None if ref_answer is None else bool(ref_answer == truth[0]),
    }
    if tcc_lat:
        out["tcc_exact_query_p50_ms"] = 1e3 * _pct(tcc_lat, 50)
    out["speedup_certified_vs_exhaustive_pot_per_segment"] = (
        out["exhaustive_pot"]["segment_p50_ms"] / out["modes"]["certified"]["segment_p50_ms"]
    )
    return out


def bench_solver(args: argparse.Namespace) -> dict:
    """Batched Sinkhorn on 30x30 problems: ours vs ot.batch.solve_batch, same costs, same run."""
    from retrieval.distances.ot import sinkhorn_costs, sinkhorn_distances
    from retrieval.synthetic import make_clips, make_episodes, make_world

    world = make_world(n_tasks=args.tasks, dim=args.dim, seed=0)
    clips, _ = make_clips(world, args.solver_pairs, n_frames=30, seed=5)
    query = make_episodes(world, 1, seed=9)[0][0][:30]
    sims = (clips.reshape(-1, args.dim) @ query.T).reshape(len(clips), 30, 30)
    costs = np.ascontiguousarray(1.0 - sims, dtype=np.float32)
    sinkhorn_costs(costs[:512], reg=args.reg)  # warm-up
    t = time.perf_counter()
    ours = sinkhorn_costs(costs, reg=args.reg)
    t_ours = time.perf_counter() - t
    t = time.perf_counter()
    sinkhorn_distances(query, clips, reg=args.reg)
    t_e2e = time.perf_counter() - t
    import torch

    n_pot = min(len(costs), args.solver_pot_pairs)
    pot_rates = {}
    for threads in (1, args.threads):  # give the baseline its best torch thread count
        torch.set_num_threads(threads)
        pot_batch_distances(costs[:256], args.reg, costs=True)
        t = time.perf_counter()
        pot = pot_batch_distances(costs[:n_pot], args.reg, costs=True)
        pot_rates[threads] = n_pot / (time.perf_counter() - t)
    best_threads = max(pot_rates, key=pot_rates.get)
    torch.set_num_threads(best_threads)
    args.pot_torch_threads = best_threads
    t_pot = n_pot / pot_rates[best_threads]
    return {
        "pot_pairs_per_s_by_torch_threads": pot_rates,
        "pairs": len(costs),
        "ours_pairs_per_s": len(costs) / t_ours,
        "ours_from_embeddings_pairs_per_s": len(costs) / t_e2e,
        "pot_solve_batch_pairs_per_s": n_pot / t_pot,
        "pot_pairs": n_pot,
        "ratio_ours_vs_pot": (len(costs) / t_ours) / (n_pot / t_pot),
        "ours_iterations_p50": float(np.median(ours.iterations)),
        "ours_iterations_max": int(ours.iterations.max()),
        "ours_converged_share": float(ours.converged.mean()),
        "max_abs_diff_vs_pot": float(np.max(np.abs(ours.distances[:n_pot] - pot))),
    }


def print_table(results: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="Imagine-Demo per size (latency per query of 4 segments)")
    for col in ("clips", "mode", "p50 ms", "p95 ms", "per seg ms", "pairs/seg", "top-1 vs exh."):
        table.add_column(col)
    for size in results["sizes"]:
        n = str(size["clips"])
        ref = size["reference_loop"]
        table.add_row(
            n,
            "reference loop (POT, 1 pair/call)",
            "",
            "",
            f"{ref['segment_ms_extrapolated']:.0f}*",
            str(size["clips"]),
            "",
        )
        table.add_row(
            n, "exhaustive batched POT", "", "", f"{size['exhaustive_pot']['segment_p50_ms']:.0f}", n, ""
        )
        ex = size["exhaustive_ours"]
        table.add_row(
            n,
            "exhaustive batched ours",
            f"{ex['query_p50_ms']:.0f}",
            "",
            f"{ex['segment_p50_ms']:.1f}",
            n,
            "1.000",
        )
        for name, m in size["modes"].items():
            table.add_row(
                n,
                name,
                f"{m['query_p50_ms']:.1f}",
                f"{m['query_p95_ms']:.1f}",
                f"{m['segment_p50_ms']:.2f}",
                f"{m['pairs_scored_mean']:.0f}",
                f"{m['top1_agreement_vs_exhaustive_ours']:.3f}",
            )
    Console().print(table)
    s = results.get("solver")
    if s:
        Console().print(
            f"solver 30x30: ours {s['ours_pairs_per_s']:.0f} pairs/s, from embeddings {s['ours_from_embeddings_pairs_per_s']:.0f}, "
            f"POT solve_batch {s['pot_solve_batch_pairs_per_s']:.0f} (x{s['ratio_ours_vs_pot']:.1f}), "
            f"max |diff| {s['max_abs_diff_vs_pot']:.2e}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--sizes", default="500,10000,100000")
    parser.add_argument("--queries", type=int, default=20, help="robot episodes (4 segments each) per size")
    parser.add_argument(
        "--exhaustive-queries", type=int, default=8, help="episodes also run exhaustively (ours)"
    )
    parser.add_argument("--pot-segments", type=int, default=8, help="segments run through exhaustive POT")
    parser.add_argument(
        "--exhaustive-pair-budget", type=int, default=1_600_000, help="caps exhaustive-ours queries"
    )
    parser.add_argument("--pot-pair-budget", type=int, default=300_000, help="caps exhaustive-POT segments")
    parser.add_argument(
        "--ref-loop-pairs", type=int, default=3000, help="pairs timed in the one-pair-per-call loop"
    )
    parser.add_argument("--tcc-max-clips", type=int, default=10_000)
    parser.add_argument("--dim", type=int, default=256)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--tasks", type=int, default=16)
    parser.add_argument("--reg", type=float, default=0.05)
    parser.add_argument("--solver-pairs", type=int, default=50_000)
    parser.add_argument("--solver-pot-pairs", type=int, default=20_000)
    parser.add_argument("--no-solver", action="store_true")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument(
        "--wait-quiet", type=float, default=0, help="wait up to this many s for other load to drop"
    )
    parser.add_argument(
        "--quiet-threshold", type=float, default=25.0, help="%% CPU of other processes deemed quiet"
    )
    parser.add_argument("--out", type=Path, default=Path("runs/bench_retrieval.json"))
    args = parser.parse_args()
    _set_threads(args.threads)
    import platform

    if args.wait_quiet:
        wait_until_quiet(args.quiet_threshold, args.wait_quiet)
    results: dict = {
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
        "other_processes_cpu_percent_at_start": _others_cpu_percent(),
        "sizes": [],
    }
    if not args.no_solver:
        results["solver"] = bench_solver(args)
    for size in [int(s) for s in args.sizes.split(",") if s]:
        others = wait_until_quiet(args.quiet_threshold, args.wait_quiet) if args.wait_quiet else None
        entry = bench_size(size, args)
        entry["other_processes_cpu_percent_before"] = others
        entry["other_processes_cpu_percent_after"] = _others_cpu_percent()
        results["sizes"].append(entry)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1))
    results["other_processes_cpu_percent_at_end"] = _others_cpu_percent()
    args.out.write_text(json.dumps(results, indent=1))
    print_table(results)
    print(f"results -> {args.out}  (* extrapolated from {args.ref_loop_pairs} timed pairs)")


if __name__ == "__main__":
    main()
