"""Mixed load on a real ``rhyme serve``: N clients for T seconds, latency per route, RSS, errors.

Each client (its own thread and keep-alive httpx client) loops over a mix of routes: health,
a clip read, a clip insert, an exact OT /imagine (120 frames, 4 x 30), and (one in ten) an unknown clip (404). Every status other than 2xx, the documented 404, 429 and 503 counts
as an error; 429/503 are counted apart (they are the service saying "busy, retry").

    python benchmarks/bench_load.py --clients 32 --seconds 60 --out runs/bench_load.json
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import threading
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import psutil
from _serve import start_server

DIM = 64
ROUTES = ("healthz", "get_clip", "add_clip", "imagine", "unknown_clip")
MIX = (0.2, 0.3, 0.2, 0.2, 0.1)  # share of each route in a client's loop


def unit(rng: np.random.Generator, *shape: int) -> list:
    x = rng.standard_normal(shape)
    return np.round(x / np.linalg.norm(x, axis=-1, keepdims=True), 5).tolist()


def client_loop(url: str, seed: int, stop_at: float, ids: list[str], out: dict) -> None:
    import httpx

    rng = np.random.default_rng(seed)
    query = {"embeddings": unit(rng, 120, DIM), "segments": 4, "frames_per_segment": 30}
    with httpx.Client(base_url=url, timeout=60) as http:
        while time.monotonic() < stop_at:
            route = ROUTES[int(rng.choice(len(ROUTES), p=MIX))]
            t0 = time.perf_counter()
            try:
                if route == "healthz":
                    r = http.get("/healthz")
                elif route == "get_clip":
                    r = http.get(f"/clips/{ids[int(rng.integers(len(ids)))]}", params={"embeddings": "false"})
                elif route == "add_clip":
                    r = http.post("/clips", json={"embeddings": unit(rng, 30, DIM), "task": "load"})
                elif route == "imagine":
                    r = http.post("/imagine", json=query)
                else:
                    r = http.get("/clips/no-such-clip")
                status = r.status_code
            except httpx.HTTPError as exc:
                status = type(exc).__name__
            out["latency"][route].append(time.perf_counter() - t0)
            out["status"][(route, status)] += 1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--clients", type=int, default=32)
    ap.add_argument("--seconds", type=float, default=60)
    ap.add_argument("--clips", type=int, default=2000)
    ap.add_argument("--port", type=int, default=8791)
    ap.add_argument("--out", type=Path, default=Path("runs/bench_load.json"))
    args = ap.parse_args()

    from retrieval.store import ClipStore, NewClip

    store = Path(tempfile.mkdtemp(prefix="rhyme-load-"))
    rng = np.random.default_rng(0)
    with ClipStore(store, dim=DIM) as s:
        ids = s.add_many(
            [NewClip(np.asarray(unit(rng, 30, DIM), np.float32), task="seed") for _ in range(args.clips)]
        )
    env = {**os.environ, "RHYME_THREADS": "2"}
    proc = start_server(["--store", str(store)], args.port, env)
    server = psutil.Process(proc.pid)
    url = f"http://127.0.0.1:{args.port}"
    rss_before = server.memory_info().rss
    out = {"latency": defaultdict(list), "status": Counter()}
    peak = [rss_before]
    stop_at = time.monotonic() + args.seconds

    def watch() -> None:
        while time.monotonic() < stop_at:
            peak[0] = max(peak[0], server.memory_info().rss)
            time.sleep(0.2)

    threads = [threading.Thread(target=watch)]
    threads += [
        threading.Thread(target=client_loop, args=(url, i, stop_at, ids, out)) for i in range(args.clients)
    ]
    cpu0 = server.cpu_times()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    cpu1 = server.cpu_times()
    rss_after = server.memory_info().rss
    proc.terminate()
    proc.wait(timeout=30)

    ok = {200, 201, 404, 429, 503}
    errors = {f"{r} {s}": n for (r, s), n in out["status"].items() if s not in ok}
    busy = sum(n for (_, s), n in out["status"].items() if s in (429, 503))
    routes = {}
    for route, lat in out["latency"].items():
        ms = np.asarray(lat) * 1e3
        routes[route] = {
            "requests": len(lat),
            "p50_ms": round(float(np.percentile(ms, 50)), 1),
            "p99_ms": round(float(np.percentile(ms, 99)), 1),
        }
    total = sum(r["requests"] for r in routes.values())
    doc = {
        "clients": args.clients,
        "seconds": args.seconds,
        "store_clips": args.clips,
        "requests": total,
        "requests_per_s": round(total / args.seconds, 1),
        "errors": errors,
        "busy_429_503": busy,
        "routes": routes,
        "server_rss_mb": {
            "before": round(rss_before / 2**20),
            "peak": round(peak[0] / 2**20),
            "after": round(rss_after / 2**20),
        },
        "server_cpu_s": round((cpu1.user + cpu1.system) - (cpu0.user + cpu0.system), 1),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()
