"""What hostile requests cost the service under its default limits: CPU seconds, peak RSS, status.

Two parts, both against the code the service runs:

* HTTP: a real ``rhyme serve`` (no models, a 16-d store of 200 clips); for each request the
  server process's CPU time and peak RSS (polled every 10 ms) around it;
* uploads: ``rhyme_data.video_decode.decode_video`` with the service's default ``VideoLimits`` in this
  process (a served upload is decoded by exactly this call), on files made here: a GIF
  bomb (a 4096 x 4096 canvas, 1,000 one-pixel frames), a 240 fps MP4, a 4096 x 4096 MP4.

* searches: ``imagine_demo`` in this process under the service's default OT work budget
  (``Settings.max_ot_work``), over 20,000 random clips with random queries, where the
  certified bounds can rule out almost nothing; the 4-segment query also without the budget;
* /act (with ``--encoder`` and ``--policy``): a real ``rhyme serve`` with those models; the
  longest prompts the limits allow (1,500 frames after resampling, at 64 px and at 640 x
  480) and the longest rollout (600 steps) with its video, the server's CPU and peak RSS.
  The cost is the models' architecture, not their training: a run of a few steps costs
  what a trained one does.

    python benchmarks/bench_hostile.py --out runs/bench_hostile.json \
        [--encoder runs/enc --policy runs/pol]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil
from _serve import REPO, start_server

sys.path.insert(0, str(REPO / "tests"))


class Peak:
    """Peak RSS of a process while a block runs (sampled every 10 ms)."""

    def __init__(self, proc: psutil.Process) -> None:
        self.proc, self.peak, self._run = proc, proc.memory_info().rss, True

    def __enter__(self) -> Peak:
        self.start_rss, self.cpu0 = self.proc.memory_info().rss, self.proc.cpu_times()
        self.t0 = time.perf_counter()
        self._thread = threading.Thread(target=self._watch, daemon=True)
        self._thread.start()
        return self

    def _watch(self) -> None:
        while self._run:
            self.peak = max(self.peak, self.proc.memory_info().rss)
            time.sleep(0.01)

    def __exit__(self, *exc: object) -> None:
        self._run = False
        self._thread.join()
        cpu1 = self.proc.cpu_times()
        self.wall_s = time.perf_counter() - self.t0
        self.cpu_s = (cpu1.user + cpu1.system) - (self.cpu0.user + self.cpu0.system)

    def row(self, status: object) -> dict:
        return {
            "status": status,
            "wall_s": round(self.wall_s, 3),
            "cpu_s": round(self.cpu_s, 3),
            "rss_before_mb": round(self.start_rss / 2**20),
            "rss_peak_mb": round(self.peak / 2**20),
        }


def http_probes(port: int) -> dict[str, dict]:
    import httpx

    from retrieval.store import ClipStore, NewClip

    store = Path(tempfile.mkdtemp(prefix="rhyme-hostile-"))
    rng = np.random.default_rng(0)
    with ClipStore(store, dim=16) as s:
        s.add_many([NewClip(rng.standard_normal((30, 16)).astype(np.float32)) for _ in range(200)])
    proc = start_server(["--store", str(store)], port, {**os.environ, "RHYME_THREADS": "2"})
    server = psutil.Process(proc.pid)
    url = f"http://127.0.0.1:{port}"
    row16 = ",".join(["1"] * 16)
    bodies = {
        "clips: 60 MiB of 1s": b'{"embeddings": [[' + b"1," * (30 * 2**20) + b"1]]}",
        "clips: 7.9M numbers (under the limit)": (
            '{"embeddings": [' + ",".join([f"[{row16}]"] * 490_000) + "]}"
        ).encode(),
        "clips: 1M frames x 16": ('{"embeddings": [' + ",".join([f"[{row16}]"] * 1_000_000) + "]}").encode(),
        "clips/batch: 10,000 x 49 x 16 (valid)": (
            '{"clips": ['
            + ",".join(['{"embeddings": [' + ",".join([f"[{row16}]"] * 49) + "]}"] * 10_000)
            + "]}"
        ).encode(),
        "imagine: 1M frames x 16": (
            '{"embeddings": [' + ",".join([f"[{row16}]"] * 1_000_000) + "]}"
        ).encode(),
        "imagine: 256 x 1024 points": json.dumps(
            {"embeddings": [[1.0] * 16] * 2048, "segments": 256, "frames_per_segment": 1024}
        ).encode(),
        "imagine: TCC 4 x 621 frames": json.dumps(
            {"embeddings": [[1.0] * 16] * 64, "metric": "tcc", "frames_per_segment": 621}
        ).encode(),
        "imagine: text/plain body": b'{"embeddings": [[1.0]]}',
    }
    out = {}
    try:
        with httpx.Client(base_url=url, timeout=120) as http:
            for name, body in bodies.items():
                path = "/" + name.split(":")[0]  # the route is the name's prefix
                ctype = "text/plain" if "text/plain" in name else "application/json"
                with Peak(server) as p:
                    r = http.post(path, content=body, headers={"content-type": ctype})
                out[name] = {**p.row(r.status_code), "body_mb": round(len(body) / 2**20, 1)}
                print(f"{name:32s} {out[name]}", flush=True)
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    return out


def upload_probes() -> dict[str, dict]:
    from test_video_decode import _gif_bomb

    from rhyme_data.video import write_video
    from rhyme_data.video_decode import VideoError, decode_video

    tmp = Path(tempfile.mkdtemp(prefix="rhyme-hostile-"))
    frames = np.zeros((2400, 64, 64, 3), dtype=np.uint8)
    frames[:, :, :, 0] = np.arange(2400)[:, None, None] % 255
    files = {
        "GIF bomb: 4096^2 canvas x 1000": _gif_bomb(),
        "MP4 240 fps x 10 s (64 px)": write_video(tmp / "fast.mp4", frames, fps=240).read_bytes(),
        "MP4 4096 x 4096 x 30": write_video(
            tmp / "huge.mp4", np.full((30, 4096, 4096, 3), 90, np.uint8), fps=12.5
        ).read_bytes(),
    }
    me = psutil.Process()
    out = {}
    for name, data in files.items():
        with Peak(me) as p:
            try:
                status: object = f"ok {decode_video(data, 64).shape[0]} frames"
            except VideoError as exc:
                status = f"{exc.status}: {exc}"
        out[name] = {**p.row(status), "file_kb": round(len(data) / 1024)}
        print(f"{name:32s} {out[name]}", flush=True)
    return out


def search_probes(clips: int = 20_000, dim: int = 16) -> dict[str, dict]:
    from retrieval.cancel import SearchGuard, guarded
    from retrieval.errors import WorkLimitExceeded
    from retrieval.imagine import imagine_demo
    from retrieval.index import ClipIndex
    from server.settings import Settings

    rng = np.random.default_rng(0)
    x = rng.standard_normal((clips, 30, dim)).astype(np.float32)
    index = ClipIndex.from_arrays(x / np.linalg.norm(x, axis=-1, keepdims=True))
    budget = Settings().max_ot_work
    cases = [(4, 30, True, None), (4, 30, True, budget), (256, 32, True, budget), (256, 32, False, budget)]
    me = psutil.Process()
    out = {}
    for segments, frames, exact, limit in cases:
        query = rng.standard_normal((segments * frames, dim)).astype(np.float32)
        guard = SearchGuard(max_ot_work=limit)
        name = f"{segments} x {frames}, {'exact' if exact else 'approximate'}, " + (
            f"budget {limit:,}" if limit else "no budget"
        )
        with Peak(me) as p:
            try:
                with guarded(guard):
                    imagine_demo(index, query, segments=segments, frames_per_segment=frames, exact=exact)
                status: object = "ok"
            except WorkLimitExceeded:
                status = 413
        out[name] = {**p.row(status), "ot_work": guard.ot_work}
        print(f"{name:48s} {out[name]}", flush=True)
    return out


def act_probes(port: int, encoder: Path, policy: Path) -> dict[str, dict]:
    import httpx

    from rhyme_data.video import write_video

    tmp = Path(tempfile.mkdtemp(prefix="rhyme-hostile-"))
    rng = np.random.default_rng(0)

    def prompt(name: str, frames: int, h: int, w: int) -> bytes:
        video = rng.integers(0, 255, size=(frames, h // 8, w // 8, 3), dtype=np.uint8)
        video = np.repeat(np.repeat(video, 8, axis=1), 8, axis=2)  # blocks: a codec's worst case is noise
        return write_video(tmp / name, video, fps=12.5).read_bytes()

    prompts = {
        "120 s prompt, 64 px": prompt("p64.mp4", 1500, 64, 64),
        "120 s prompt, 640 x 480": prompt("p480.mp4", 1500, 480, 640),
        "10 s prompt, 64 px": prompt("p10.mp4", 125, 64, 64),
    }
    cases = [
        ("120 s prompt, 64 px", {"max_steps": "600", "return_video": "true"}),
        ("120 s prompt, 640 x 480", {"max_steps": "600", "return_video": "true"}),
        ("10 s prompt, 64 px", {"max_steps": "600", "return_video": "true"}),
        ("10 s prompt, 64 px", {"max_steps": "600"}),
    ]
    store = tmp / "store"
    args = ["--store", str(store), "--encoder", str(encoder), "--policy", str(policy)]
    proc = start_server(args, port, {**os.environ, "RHYME_THREADS": "2"})
    server = psutil.Process(proc.pid)
    out = {}
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=300) as http:
            for prompt_name, fields in cases:
                name = f"act: {prompt_name}, {fields['max_steps']} steps" + (
                    " + video" if "return_video" in fields else ""
                )
                data = prompts[prompt_name]
                with Peak(server) as p:
                    r = http.post("/act", files={"video": ("p.mp4", data)}, data=fields)
                row = {**p.row(r.status_code), "file_kb": round(len(data) / 1024)}
                if r.status_code == 200:
                    row["server_ms"] = {k: round(v) for k, v in r.json()["timings_ms"].items()}
                out[name] = row
                print(f"{name:48s} {row}", flush=True)
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--port", type=int, default=8792)
    ap.add_argument("--out", type=Path, default=Path("runs/bench_hostile.json"))
    ap.add_argument("--encoder", type=Path, help="An encoder run: adds the /act probes (with --policy).")
    ap.add_argument("--policy", type=Path, help="A policy run trained with that encoder.")
    ap.add_argument("--only-act", action="store_true", help="Run the /act probes alone.")
    args = ap.parse_args()
    doc: dict[str, dict] = {}
    if not args.only_act:
        doc = {"http": http_probes(args.port), "uploads": upload_probes(), "searches": search_probes()}
    if args.encoder and args.policy:
        doc["act"] = act_probes(args.port + 1, args.encoder, args.policy)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
