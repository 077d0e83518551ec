"""Retrieval at scale: certified search at 100k-1M clips, the Ray backend, restart cost, a cost model.

Each store size runs in its own subprocess (so its peak RSS is its own), on structured
synthetic clips (``retrieval.synthetic``, 16 tasks, 256-d, 30 frames), built in chunks
so no copy of the whole store is ever in RAM:

* ``sizes``: per-segment p50/p95 of the certified search, pairs scored, peak RSS
  (``VmHWM``: build and queries), and the top-1 against the exhaustive scan on the first
  ``--checked-segments`` segments (the scan reads every clip; the peak RSS with it is
  reported apart). Sizes from ``--disk-from`` up store clips as float16 in a file read
  with pread (``ClipIndex(storage="float16", directory=...)``); smaller ones as float32 in
  RAM, the service's default.
* ``ray``: the same queries on one index, then on the Ray backend with 1 and 2 shards
  (``retrieval.sharded``): identical answers (clip and distance) and the time per query.
* ``restart``: a ``ClipStore`` of ``--restart-clips`` clips closed and opened again
  (SQLite -> index), float32 in RAM and float16 on disk.
* ``model``: the cost model of docs/BENCHMARKS.md fitted on all sizes but the largest,
  checked on the largest, and projected to 10M and 100M clips over K machines.

    python benchmarks/bench_scale.py --sizes 100000,300000,1000000 --out docs/results/bench-scale.json
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CHUNK = 20_000  # clips generated and added at a time
DIM, FRAMES, TASKS = 256, 30, 16


def _status_kb(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    return 0


def disk_read_gb() -> float:
    """Bytes this process has made the kernel fetch from storage (``/proc/self/io`` read_bytes)."""
    for line in Path("/proc/self/io").read_text().splitlines():
        if line.startswith("read_bytes:"):
            return int(line.split()[1]) / 2**30
    return 0.0


def peak_rss_gb() -> float:
    return _status_kb("VmHWM") / 2**20


def rss_gb() -> float:
    return _status_kb("VmRSS") / 2**20


def _pct(values, q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q)) if len(values) else float("nan")


def world():
    from retrieval.synthetic import make_world

    return make_world(n_tasks=TASKS, dim=DIM, seed=0)


def clip_chunks(n_clips: int, chunk: int = CHUNK):
    """``(clips [m, F, D], ClipInfo list)`` chunks of the synthetic store; the same for every caller."""
    from retrieval.index import ClipInfo
    from retrieval.synthetic import make_clips

    w = world()
    for start in range(0, n_clips, chunk):
        m = min(chunk, n_clips - start)
        clips, tasks = make_clips(w, m, n_frames=FRAMES, seed=1 + start // chunk)
        infos = [
            ClipInfo(key=start + i, clip_id=str(start + i), n_frames=FRAMES, task=str(t))
            for i, t in enumerate(tasks)
        ]
        yield clips, infos


def fill(index, n_clips: int, desc: str):
    from tqdm import tqdm

    for clips, infos in tqdm(clip_chunks(n_clips), desc=desc, unit="chunk", total=-(-n_clips // CHUNK)):
        index.add(clips, infos)
    return index


def make_episodes(n: int) -> list[np.ndarray]:
    """Robot episodes ``[T, D]`` (4 tasks each): the queries."""
    from retrieval.synthetic import make_episodes as synth

    return synth(world(), n, frames_per_task=60, seed=7)[0]


def segments_of(episode: np.ndarray) -> np.ndarray:
    from retrieval.imagine import prepare_query

    return prepare_query(episode, DIM, 4, FRAMES)[0]


def one_size(args: argparse.Namespace) -> dict:
    """Runs in a subprocess: build, query, check against the exhaustive scan."""
    from tqdm import tqdm

    from retrieval.search import SearchConfig, certified_ot, scan

    n = args.one_size
    on_disk = n >= args.disk_from
    storage = "float16" if on_disk else "float32"
    directory = args.work_dir / f"index-{n}" if on_disk else None
    from retrieval.index import ClipIndex

    t0 = time.perf_counter()
    index = ClipIndex(
        DIM,
        FRAMES,
        capacity=n,
        storage=storage,
        directory=directory,
        sketch_directions=args.sketch_directions,
    )
    fill(index, n, f"build {n:,}")
    build_s = time.perf_counter() - t0
    queries = [segments_of(e) for e in make_episodes(args.queries)]
    cfg = SearchConfig()
    out: dict = {"clips": n, "storage": storage, "memory_mapped": on_disk, "build_s": build_s}
    out["index_ram_gb"] = index.nbytes() / 2**30
    out["index_file_gb"] = index.file_bytes() / 2**30
    out["rss_after_build_gb"] = rss_gb()
    with index.lock.read():
        certified_ot(index, queries[0], cfg)  # warm-up: kernels compiled, pages of the hot arrays read
        per_query, pairs, bounded, answers = [], [], [], []
        read_before = disk_read_gb()
        for q in tqdm(queries, desc=f"certified {n:,}"):
            t = time.perf_counter()
            hits = certified_ot(index, q, cfg)
            per_query.append(time.perf_counter() - t)
            pairs += [h.candidates_scored for h in hits]
            bounded += [h.stats["bounded"] for h in hits]
            answers += [(h.slot, h.distance) for h in hits]
        out["disk_read_gb_during_queries"] = disk_read_gb() - read_before  # page-cache misses
        scan_times = []
        for q in queries[:8]:  # the centroid pass alone, all 4 segments
            centroids = q.mean(axis=1, dtype=np.float64).astype(np.float32)
            t = time.perf_counter()
            index.centroid_sq_distances(centroids)
            scan_times.append(time.perf_counter() - t)
        out["peak_rss_gb"] = peak_rss_gb()  # build + certified queries: what serving needs
        n_check = max(1, args.checked_segments // 4)
        truth = []
        for q in tqdm(queries[:n_check], desc=f"exhaustive {n:,}"):
            truth += [(h.slot, h.distance) for h in scan(index, q, "ot", cfg)]
    seg = np.asarray(per_query) * 1e3 / 4
    checked = len(truth)
    equal = sum(a[0] == t[0] for a, t in zip(answers[:checked], truth, strict=True))
    out.update(
        queries=len(queries),
        segments=len(pairs),
        p50_ms_per_segment=float(np.percentile(seg, 50)),
        p95_ms_per_segment=float(np.percentile(seg, 95)),
        pairs_scored_per_segment={
            "mean": float(np.mean(pairs)),
            "p50": float(np.median(pairs)),
            "max": int(max(pairs)),
        },
        bounded_per_segment_mean=float(np.mean(bounded)),
        centroid_pass_ms_per_query=float(np.median(scan_times) * 1e3),
        top1_equal=int(equal),
        top1_checked=int(checked),
        max_distance_gap_checked=float(max(abs(a[1] - t[1]) for a, t in zip(answers, truth, strict=False))),
        peak_rss_with_exhaustive_gb=peak_rss_gb(),
    )
    index.close()
    if directory is not None:  # its pages would crowd the next size's file out of the page cache
        shutil.rmtree(directory, ignore_errors=True)
    return out


def bench_ray(args: argparse.Namespace) -> dict:
    """The same queries on one index and on the Ray backend with 1 and 2 shards."""
    from retrieval.imagine import imagine_demo
    from retrieval.index import ClipIndex
    from retrieval.sharded import ShardedIndex

    n = args.ray_clips
    episodes = make_episodes(args.queries)

    def answers_of(index) -> tuple[list, list[float]]:
        imagine_demo(index, episodes[0])  # warm-up (Ray workers compile the kernels)
        got, times = [], []
        for episode in episodes:
            t = time.perf_counter()
            res = imagine_demo(index, episode)
            times.append(time.perf_counter() - t)
            got += [(s.clip_id, s.distance) for s in res.segments]
        return got, times

    out: dict = {"clips": n, "queries": len(episodes)}
    single = fill(ClipIndex(DIM, FRAMES, capacity=n), n, f"build {n:,} (single)")
    base, base_t = answers_of(single)
    out["single_ms_per_query_p50"] = _pct(base_t, 50) * 1e3
    single.close()
    del single
    for shards in (1, 2):
        t0 = time.perf_counter()
        sharded = fill(
            ShardedIndex(DIM, FRAMES, shards=shards, backend="ray"), n, f"build {n:,} ({shards} ray shards)"
        )
        load_s = time.perf_counter() - t0
        got, times = answers_of(sharded)
        sharded.close()
        out[f"shards_{shards}"] = {
            "load_s": load_s,
            "ms_per_query_p50": _pct(times, 50) * 1e3,
            "identical": got == base,
            "segments_compared": len(got),
        }
    out["shards"] = 2
    out["identical"] = out["shards_1"]["identical"] and out["shards_2"]["identical"]
    out["overhead_ms_per_query"] = out["shards_1"]["ms_per_query_p50"] - out["single_ms_per_query_p50"]
    return out


def bench_restart(args: argparse.Namespace) -> dict:
    """A ClipStore closed and opened again: SQLite rows -> index, per storage."""
    from tqdm import tqdm

    from retrieval.store import ClipStore, NewClip

    n = args.restart_clips
    store_dir = args.work_dir / "restart-store"
    shutil.rmtree(store_dir, ignore_errors=True)
    t0 = time.perf_counter()
    with ClipStore(store_dir, dim=DIM) as store:
        for clips, infos in tqdm(clip_chunks(n, 5000), desc=f"store {n:,}", total=-(-n // 5000)):
            store.add_many(
                [NewClip(c, i.clip_id, i.task, None, {}) for c, i in zip(clips, infos, strict=True)]
            )
    out: dict = {
        "clips": n,
        "write_s": time.perf_counter() - t0,
        "sqlite_gb": sum(p.stat().st_size for p in store_dir.glob("clips.sqlite*")) / 2**30,
    }
    for storage, on_disk in (("float32", False), ("float16", True)):
        t0 = time.perf_counter()
        with ClipStore(store_dir, index_storage=storage, index_on_disk=on_disk) as store:
            out[f"open_{storage}{'_disk' if on_disk else ''}_s"] = time.perf_counter() - t0
            assert len(store) == n
    shutil.rmtree(store_dir, ignore_errors=True)
    return out


def fit_model(sizes: dict[str, dict], ray: dict | None) -> dict:
    """ms/segment(N) = pass * N / 4 + k * pairs(N), pairs(N) = c N^a; fitted on all sizes but the
    largest and checked on it (docs/BENCHMARKS.md). ``k`` is the cost of a scored pair with its
    share of the bounding work (candidates bounded grow with the pairs scored)."""
    ns = sorted(int(k) for k in sizes)
    fit_ns, check_n = ns[:-1], ns[-1]

    def row(n: int) -> dict:
        return sizes[str(n)]

    pass_per_clip = float(np.mean([row(n)["centroid_pass_ms_per_query"] / n for n in fit_ns]))
    pairs_fit = [row(n)["pairs_scored_per_segment"]["mean"] for n in fit_ns]
    if len(fit_ns) > 1:
        a, log_c = np.polyfit(np.log(fit_ns), np.log(pairs_fit), 1)
    else:
        a, log_c = 1.0, np.log(pairs_fit[0] / fit_ns[0])
    a, c = float(a), float(np.exp(log_c))
    k_pair = float(
        np.mean(
            [
                (row(n)["p50_ms_per_segment"] - pass_per_clip * n / 4)
                / row(n)["pairs_scored_per_segment"]["mean"]
                for n in fit_ns
            ]
        )
    )

    def pairs(n: float) -> float:
        return c * n**a

    def seg_ms(n: float) -> float:
        return pass_per_clip * n / 4 + k_pair * pairs(n)

    # RAM: linear in N over the sizes stored in a file (centroids twice, sketches, records).
    filed = [n for n in ns if row(n)["memory_mapped"]] or ns
    if len(filed) > 1:
        ram_per_clip, ram_base = (
            float(v) for v in np.polyfit(filed, [row(n)["peak_rss_gb"] for n in filed], 1)
        )
    else:
        ram_per_clip, ram_base = row(filed[0])["peak_rss_gb"] / filed[0], 0.0
    disk_per_clip = FRAMES * DIM * 2  # the float16 clip file, bytes
    overhead = ray["overhead_ms_per_query"] / 4 if ray else 0.0
    projections = []
    for total in (10_000_000, 100_000_000):
        for machines in (1, 4, 16, 64):
            per = total / machines
            projections.append(
                {
                    "clips": total,
                    "machines": machines,
                    "clips_per_machine": per,
                    "ms_per_segment": seg_ms(per) + (overhead if machines > 1 else 0.0),
                    "ram_gb_per_machine": ram_base + ram_per_clip * per,
                    "disk_gb_per_machine": disk_per_clip * per / 2**30,
                }
            )
    return {
        "form": "ms/segment = pass_ms_per_clip * N / 4 + k_pair * pairs(N), pairs(N) = c N^a; "
        "RAM = base + per_clip * N; shards add the Ray overhead per segment",
        "fitted_on": fit_ns,
        "pass_ms_per_clip_per_query": pass_per_clip,
        "k_pair_ms": k_pair,
        "pairs_law": {"a": a, "c": c},
        "ram_gb_per_million_clips": ram_per_clip * 1e6,
        "ram_base_gb": ram_base,
        "check": {
            "clips": check_n,
            "predicted_ms_per_segment": seg_ms(check_n),
            "measured_ms_per_segment": row(check_n)["p50_ms_per_segment"],
            "predicted_pairs": pairs(check_n),
            "measured_pairs": row(check_n)["pairs_scored_per_segment"]["mean"],
        },
        "projections": projections,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="100000,300000,1000000")
    parser.add_argument("--queries", type=int, default=16, help="robot episodes per size (4 segments each)")
    parser.add_argument(
        "--checked-segments", type=int, default=8, help="segments checked against the full scan"
    )
    parser.add_argument("--disk-from", type=int, default=300_000, help="float16 in a file from this size up")
    parser.add_argument("--ray-clips", type=int, default=100_000, help="0 = skip the Ray comparison")
    parser.add_argument("--restart-clips", type=int, default=100_000, help="0 = skip the restart measurement")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--sketch-directions", type=int, default=32, help="r of the sliced bound")
    parser.add_argument("--work-dir", type=Path, default=REPO / "runs" / "bench_scale")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "results" / "bench-scale.json")
    parser.add_argument("--one-size", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    os.environ.setdefault("RHYME_THREADS", str(args.threads))
    args.work_dir.mkdir(parents=True, exist_ok=True)
    if args.one_size:
        print("RESULT " + json.dumps(one_size(args)), flush=True)
        return

    command = "python benchmarks/bench_scale.py " + " ".join(sys.argv[1:])
    out: dict = {"command": command.strip(), "threads": args.threads, "sizes": {}}
    started = time.perf_counter()
    for n in (int(s) for s in args.sizes.split(",")):
        proc = subprocess.run(
            [sys.executable, __file__, "--one-size", str(n), *sys.argv[1:]],
            stdout=subprocess.PIPE,
            text=True,
            check=True,
        )
        line = next(x for x in proc.stdout.splitlines() if x.startswith("RESULT "))
        out["sizes"][str(n)] = json.loads(line[len("RESULT ") :])
        print(json.dumps(out["sizes"][str(n)], indent=1), flush=True)
    out["ray"] = bench_ray(args) if args.ray_clips else None
    out["restart"] = bench_restart(args) if args.restart_clips else None
    if len(out["sizes"]) >= 2:
        out["model"] = fit_model(out["sizes"], out["ray"])
    out["wall_s"] = time.perf_counter() - started
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps({k: v for k, v in out.items() if k != "sizes"}, indent=1))


if __name__ == "__main__":
    main()
