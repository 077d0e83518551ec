"""The faults a store meets in the field, tried as an operator meets them, against a real
``rhyme serve`` (16-d clips, loopback). Writes one JSON of counts:

* ``full_disk``: the store on a small tmpfs (``--fs-mb``, mounted here: needs root) with a
  ballast file; ``--clients`` writers post batches until each has been refused
  ``--refusals`` times, while a poller reads ``/healthz`` and a reader runs ``GET /clips/{id}``
  and ``POST /imagine``. Then the ballast is deleted (space freed, no restart), every writer
  posts once more, the server restarts and every acknowledged clip is fetched.
* ``damaged``: a store of ``--damaged-clips`` clips with 3 pages overwritten mid-file:
  ``rhyme serve`` (exit status, stderr lines), ``rhyme store check``, ``rhyme store recover``,
  and the recovered store served.
* ``backup``: ``rhyme store backup`` of a served store taking inserts from 8 clients; the
  copy checked, served, and every clip acknowledged before the backup started fetched.

    python benchmarks/store_faults.py --out docs/results/store-faults.json
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import json
import os
import shlex
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _serve import REPO, free_port, start_server  # noqa: E402

DIM = 16
PAGE = 4096


def _batch(rng: np.random.Generator, n: int, frames: int) -> dict:
    clips = []
    for _ in range(n):
        z = rng.normal(size=(frames, DIM)).astype(np.float32)
        z /= np.linalg.norm(z, axis=1, keepdims=True)
        clips.append({"id": uuid.uuid4().hex, "embeddings": z.tolist(), "task": "kettle"})
    return {"clips": clips}


def _rhyme(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-c", "from rhyme_cli import app; app()", *args]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=timeout)


class Server:
    """``rhyme serve --store DIR --dim 16`` on a free port, stopped on exit."""

    def __init__(self, store: Path) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {**os.environ, "RHYME_TORCH_THREADS": "1"}
        self.proc = start_server(["--store", str(store), "--dim", str(DIM)], self.port, env)

    def __enter__(self) -> Server:
        return self

    def __exit__(self, *_: object) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def _count_present(url: str, ids: list[str]) -> int:
    with httpx.Client(base_url=url, timeout=30) as http:
        return sum(http.get(f"/clips/{i}").status_code == 200 for i in ids)


@contextlib.contextmanager
def small_filesystem(path: Path, megabytes: int) -> Iterator[Path]:
    path.mkdir(parents=True)
    subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={megabytes}m", "tmpfs", str(path)], check=True)
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def full_disk(work: Path, fs_mb: int, clients: int, refusals: int, ballast_mb: float) -> dict:
    with small_filesystem(work / "fs", fs_mb) as fs:
        ballast = fs / "ballast"  # what the operator deletes to free space
        ballast.write_bytes(b"\0" * int(ballast_mb * 2**20))
        statuses: collections.Counter = collections.Counter()
        health: collections.Counter = collections.Counter()
        reads: collections.Counter = collections.Counter()
        acknowledged: list[str] = []
        refused_detail: list[str] = []
        full = threading.Event()
        lock = threading.Lock()
        with Server(fs / "store") as server:

            def writer(seed: int) -> None:
                rng = np.random.default_rng(seed)
                refused = 0
                with httpx.Client(base_url=server.url, timeout=60) as http:
                    while refused < refusals:
                        r = http.post("/clips/batch", json=_batch(rng, 8, 60))
                        with lock:
                            statuses[r.status_code] += 1
                            if r.status_code in (200, 201):
                                acknowledged.extend(r.json()["ids"])
                            elif r.status_code == 507:
                                refused += 1
                                full.set()
                                if not refused_detail:
                                    refused_detail.append(r.json()["detail"])
                            else:
                                refused += 1  # counted in statuses; keeps a broken run finite

            def poller(stop: threading.Event) -> None:
                rng = np.random.default_rng(99)
                query = {"embeddings": _batch(rng, 1, 40)["clips"][0]["embeddings"], "segments": 2}
                with httpx.Client(base_url=server.url, timeout=60) as http:
                    while not stop.is_set():
                        try:
                            h = http.get("/healthz")
                            health[(h.status_code, h.json()["store"]["writable"])] += 1
                            if full.is_set() and acknowledged:
                                reads["get", http.get(f"/clips/{acknowledged[0]}").status_code] += 1
                                reads["imagine", http.post("/imagine", json=query).status_code] += 1
                        except httpx.HTTPError as exc:
                            health[f"error: {type(exc).__name__}"] += 1
                        time.sleep(0.05)

            stop = threading.Event()
            poll = threading.Thread(target=poller, args=(stop,))
            poll.start()
            writers = [threading.Thread(target=writer, args=(s,)) for s in range(clients)]
            started = time.monotonic()
            for t in writers:
                t.start()
            for t in writers:
                t.join()
            seconds_to_full = time.monotonic() - started
            with httpx.Client(base_url=server.url, timeout=30) as http:
                while_full = http.get("/healthz").json()
                metrics = [
                    line
                    for line in http.get("/metrics").text.splitlines()
                    if line.startswith(("rhyme_store_writable", "rhyme_store_full_refusals_total"))
                ]
                ballast.unlink()
                rng = np.random.default_rng(1234)
                after_free = collections.Counter()
                for _ in range(clients):
                    r = http.post("/clips/batch", json=_batch(rng, 8, 60))
                    after_free[r.status_code] += 1
                    if r.status_code in (200, 201):
                        acknowledged.extend(r.json()["ids"])
                writable_after = http.get("/healthz").json()["store"]["writable"]
            stop.set()
            poll.join()
        with Server(fs / "store") as again:
            present = _count_present(again.url, acknowledged)
            clips_after_restart = httpx.get(f"{again.url}/healthz", timeout=30).json()["clips"]
    return {
        "filesystem_mb": fs_mb,
        "ballast_mb": ballast_mb,
        "clients": clients,
        "batch": "8 clips x 60 frames x 16-d",
        "seconds_until_every_writer_refused": round(seconds_to_full, 2),
        "write_statuses": {str(k): v for k, v in sorted(statuses.items())},
        "refused_detail": refused_detail[0] if refused_detail else None,
        "healthz": {f"{k[0]} writable={k[1]}" if isinstance(k, tuple) else k: v for k, v in health.items()},
        "healthz_while_full": {"status": while_full["status"], "store": while_full["store"]},
        "metrics_while_full": metrics,
        "reads_while_full": {f"{k[0]} {k[1]}": v for k, v in sorted(reads.items())},
        "writes_after_space_freed": {str(k): v for k, v in after_free.items()},
        "writable_after_space_freed": writable_after,
        "acknowledged_clips": len(acknowledged),
        "acknowledged_present_after_restart": present,
        "clips_after_restart": clips_after_restart,
        "responses_500": statuses.get(500, 0) + reads.get(("get", 500), 0) + reads.get(("imagine", 500), 0),
    }


def _store_with_clips(url: str, n: int) -> list[str]:
    rng = np.random.default_rng(2)
    ids: list[str] = []
    with httpx.Client(base_url=url, timeout=60) as http:
        while len(ids) < n:
            r = http.post("/clips/batch", json=_batch(rng, min(50, n - len(ids)), 60))
            r.raise_for_status()
            ids += r.json()["ids"]
    return ids


def damaged(work: Path, clips: int) -> dict:
    store = work / "damaged"
    with Server(store) as server:
        ids = _store_with_clips(server.url, clips)
    db = store / "clips.sqlite"
    pages = db.stat().st_size // PAGE
    with open(db, "r+b") as fh:  # garbage over 3 pages mid-file, the header page intact
        fh.seek(pages // 2 * PAGE)
        fh.write(np.random.default_rng(9).integers(0, 256, 3 * PAGE, dtype=np.uint8).tobytes())
    served = _rhyme("serve", "--store", str(store), "--port", "0", timeout=120)
    stderr = [line for line in served.stderr.splitlines() if line.strip()]
    check = _rhyme("store", "check", str(store), "--json")
    report = json.loads(check.stdout)
    recover = _rhyme("store", "recover", str(store), "--out", str(work / "recovered"))
    result = json.loads(recover.stdout[: recover.stdout.rindex("}") + 1])
    check_new = _rhyme("store", "check", str(work / "recovered"))
    with Server(work / "recovered") as new:
        served_clips = httpx.get(f"{new.url}/healthz", timeout=30).json()["clips"]
    return {
        "clips": len(ids),
        "file_pages": int(pages),
        "pages_overwritten": 3,
        "serve_exit": served.returncode,
        "serve_stderr_lines": len(stderr),
        "serve_stderr": stderr[0] if stderr else "",
        "traceback": "Traceback" in served.stderr + served.stdout,
        "check_exit": check.returncode,
        "check_ok": report["ok"],
        "check_found": {
            k: len(report[k]) for k in ("file_errors", "unreadable_keys", "bad_rows") if k in report
        },
        "recover_exit": recover.returncode,
        "recovered": result["recovered"],
        "lost": result["lost"],
        "recovered_store_check_exit": check_new.returncode,
        "recovered_store_serves_clips": served_clips,
    }


def backup(work: Path, writers: int) -> dict:
    acknowledged: list[tuple[float, list[str]]] = []
    errors: list[str] = []
    stop = threading.Event()
    with Server(work / "live") as server:

        def writer(seed: int) -> None:
            rng = np.random.default_rng(seed)
            with httpx.Client(base_url=server.url, timeout=60) as http:
                while not stop.is_set():
                    r = http.post("/clips/batch", json=_batch(rng, 4, 30))
                    if r.status_code in (200, 201):
                        acknowledged.append((time.monotonic(), r.json()["ids"]))
                    else:
                        errors.append(f"{r.status_code} {r.text[:200]}")

        threads = [threading.Thread(target=writer, args=(s,)) for s in range(writers)]
        for t in threads:
            t.start()
        time.sleep(3)
        started = time.monotonic()
        before = sorted({i for when, ids in list(acknowledged) if when < started for i in ids})
        run = _rhyme("store", "backup", str(work / "live"), "--out", str(work / "copy"))
        backup_seconds = time.monotonic() - started
        time.sleep(1)
        stop.set()
        for t in threads:
            t.join(timeout=60)
        live_clips = httpx.get(f"{server.url}/healthz", timeout=30).json()["clips"]
    check = _rhyme("store", "check", str(work / "copy"))
    with Server(work / "copy") as copy:
        copy_clips = httpx.get(f"{copy.url}/healthz", timeout=30).json()["clips"]
        present = _count_present(copy.url, before)
    return {
        "writers": writers,
        "backup_exit": run.returncode,
        "backup_seconds": round(backup_seconds, 2),
        "write_errors": len(errors),
        "acknowledged_before_backup": len(before),
        "of_those_in_copy": present,
        "copy_clips": copy_clips,
        "live_clips_at_end": live_clips,
        "copy_check_exit": check.returncode,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fs-mb", type=int, default=24, help="Size of the tmpfs the store fills.")
    ap.add_argument("--ballast-mb", type=float, default=4.0, help="Freed once the disk is full.")
    ap.add_argument("--clients", type=int, default=4, help="Writers filling the disk.")
    ap.add_argument("--refusals", type=int, default=25, help="507s each writer takes before stopping.")
    ap.add_argument("--damaged-clips", type=int, default=400)
    ap.add_argument("--backup-writers", type=int, default=8)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    if os.geteuid() != 0:
        sys.exit("store_faults.py mounts a tmpfs for the full disk: run it as root")
    with tempfile.TemporaryDirectory(prefix="rhyme-faults-") as tmp:
        work = Path(tmp)
        print("full disk ...", flush=True)
        result = {"full_disk": full_disk(work, args.fs_mb, args.clients, args.refusals, args.ballast_mb)}
        print("damaged store ...", flush=True)
        result["damaged"] = damaged(work, args.damaged_clips)
        print("backup under writers ...", flush=True)
        result["backup"] = backup(work, args.backup_writers)
    result["command"] = "python benchmarks/store_faults.py " + shlex.join(sys.argv[1:])
    result["measured"] = time.strftime("%Y-%m-%d")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
