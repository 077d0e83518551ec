"""HTTP benchmark: POST /imagine throughput and latency with concurrent clients, loopback only.

Builds (or reuses) a store of synthetic clips, starts ``rhyme serve`` in a subprocess,
and runs a bounded number of requests from ``--clients`` threads, each with its own
keep-alive httpx client. Request bodies are robot episodes (~240 frames x 256) with
values written to 6 decimals (about what a float32 client sends).

    python benchmarks/bench_http.py --clips 10000 --clients 8 --requests 400 --out runs/bench_http.json
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from _serve import free_port, start_server

REPO = Path(__file__).resolve().parents[1]


def build_store(directory: Path, n_clips: int, dim: int, tasks: int) -> None:
    from tqdm import tqdm

    from retrieval.store import ClipStore, NewClip
    from retrieval.synthetic import make_clips, make_world

    world = make_world(n_tasks=tasks, dim=dim, seed=0)
    clips, labels = make_clips(world, n_clips, seed=1)
    with ClipStore(directory, dim=dim) as store:
        have = len(store)
        for start in tqdm(range(have, n_clips, 1000), desc="building store"):
            batch = [
                NewClip(clips[i], clip_id=f"clip{i}", task=str(labels[i]))
                for i in range(start, min(n_clips, start + 1000))
            ]
            store.add_many(batch)


def run_load(url: str, bodies: list[bytes], clients: int, total: int) -> dict:
    import httpx

    latencies: list[float] = []
    search_ms: list[float] = []
    failures: list[str] = []
    lock = threading.Lock()
    counter = iter(range(total))

    def client(k: int) -> None:
        with httpx.Client(base_url=url, timeout=120, headers={"content-type": "application/json"}) as http:
            while True:
                with lock:
                    i = next(counter, None)
                if i is None:
                    return
                t = time.perf_counter()
                r = http.post("/imagine", content=bodies[(i + k) % len(bodies)])
                dt = time.perf_counter() - t
                with lock:
                    if r.status_code == 200:
                        latencies.append(dt)
                        search_ms.append(r.json()["timings_ms"]["search"])
                    else:
                        failures.append(f"{r.status_code} {r.text[:200]}")

    threads = [threading.Thread(target=client, args=(k,)) for k in range(clients)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    lat = np.asarray(latencies) * 1e3
    return {
        "requests": len(latencies),
        "failures": len(failures),
        "failure_examples": failures[:3],
        "wall_s": wall,
        "requests_per_s": len(latencies) / wall,
        "p50_ms": float(np.percentile(lat, 50)),
        "p95_ms": float(np.percentile(lat, 95)),
        "p99_ms": float(np.percentile(lat, 99)),
        "server_search_p50_ms": float(np.percentile(search_ms, 50)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--clips", type=int, default=10_000)
    parser.add_argument("--clients", type=int, default=8)
    parser.add_argument("--requests", type=int, default=400)
    parser.add_argument("--dim", type=int, default=256)
    parser.add_argument("--tasks", type=int, default=16)
    parser.add_argument(
        "--store", type=Path, default=None, help="reuse/build the store here (default: a temp dir)"
    )
    parser.add_argument("--port", type=int, default=0)
    parser.add_argument("--modes", default="exact,approx", help="comma list of exact, approx")
    parser.add_argument("--out", type=Path, default=Path("runs/bench_http.json"))
    args = parser.parse_args()

    from retrieval.synthetic import make_episodes, make_world

    tmp = None
    store = args.store
    if store is None:
        tmp = tempfile.TemporaryDirectory(prefix="rhyme-bench-")
        store = Path(tmp.name) / "store"
    t = time.perf_counter()
    build_store(store, args.clips, args.dim, args.tasks)
    build_s = time.perf_counter() - t
    port = args.port or free_port()
    t = time.perf_counter()
    proc = start_server(
        ["--store", str(store)], port, {**os.environ, "RHYME_THREADS": os.environ.get("RHYME_THREADS", "2")}
    )
    startup_s = time.perf_counter() - t
    url = f"http://127.0.0.1:{port}"
    world = make_world(n_tasks=args.tasks, dim=args.dim, seed=0)
    episodes, _ = make_episodes(world, 16, frames_per_task=60, seed=21)
    results: dict = {
        "args": {k: str(v) for k, v in vars(args).items()},
        "build_store_s": build_s,
        "startup_s": startup_s,
    }
    try:
        for mode in [m for m in args.modes.split(",") if m]:
            exact = mode == "exact"
            bodies = [
                json.dumps(
                    {"embeddings": np.round(ep.astype(np.float64), 6).tolist(), "exact": exact}
                ).encode()
                for ep in episodes
            ]
            results["body_bytes_mean"] = float(np.mean([len(b) for b in bodies]))
            run_load(url, bodies, args.clients, 2 * args.clients)  # warm-up
            results[mode] = run_load(url, bodies, args.clients, args.requests)
            print(mode, json.dumps(results[mode], indent=1))
    finally:
        proc.terminate()
        proc.wait(timeout=30)
        if tmp is not None:
            tmp.cleanup()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1))
    print(f"results -> {args.out}")


if __name__ == "__main__":
    main()
