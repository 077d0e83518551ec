"""End to end: a real ``rhyme serve`` process (uvicorn) and a real HTTP client (httpx)."""

from __future__ import annotations

import os
import threading
import time

import httpx
import numpy as np
import pytest
from retrieval_fixtures import ServerProcess, small_clips, small_episodes

from retrieval.imagine import imagine_demo
from retrieval.store import ClipStore

pytestmark = pytest.mark.slow  # a real server process or the whole pipeline (fast lane: -m 'not slow')

DIM = 16


@pytest.fixture
def data():
    world, clips, tasks = small_clips(n=120, dim=DIM, frames=20)
    return world, clips, tasks


def _clip_body(clip: np.ndarray, clip_id: str, task: int | None = None) -> dict:
    return {"embeddings": clip.tolist(), "id": clip_id, "task": None if task is None else str(task)}


@pytest.mark.parametrize("storage", ["float32", "float16"])
def test_service_answers_like_the_library_and_keeps_acknowledged_clips_across_kill_9(tmp_path, data, storage):
    """float16 runs with the index memory-mapped from files (which a kill -9 leaves behind)."""
    world, clips, tasks = data
    store_dir = tmp_path / "store"
    index_args = ("--index-storage", storage) + (("--index-on-disk",) if storage == "float16" else ())
    index_kwargs = {"index_storage": storage, "index_on_disk": storage == "float16"}
    server = ServerProcess(store_dir, ("--dim", str(DIM), *index_args))
    try:
        with httpx.Client(base_url=server.url, timeout=30) as http:
            assert http.get("/healthz").json()["dim"] == DIM
            r = http.post(
                "/clips/batch",
                json={
                    "clips": [
                        _clip_body(c, f"b{i}", t)
                        for i, (c, t) in enumerate(zip(clips[:80], tasks[:80], strict=True))
                    ]
                },
            )
            assert r.status_code == 201 and r.json()["ids"] == [f"b{i}" for i in range(80)]
            acknowledged = list(r.json()["ids"])
            for i in range(80, 120):
                r = http.post("/clips", json=_clip_body(clips[i], f"s{i}"))
                assert r.status_code == 201
                acknowledged.append(r.json()["id"])
            assert http.delete("/clips/b3").status_code == 200
            acknowledged.remove("b3")
            episode = small_episodes(world, 1)[0]
            over_http = http.post("/imagine", json={"embeddings": episode.tolist()}).json()
        # The same store read by the library in this process gives the same answer.
        with ClipStore(store_dir, read_only=True, **index_kwargs) as store:
            local = imagine_demo(store, episode)
        assert [s["clip_id"] for s in over_http["segments"]] == local.clip_ids
        np.testing.assert_allclose(
            [s["distance"] for s in over_http["segments"]], [s.distance for s in local.segments]
        )
        server.kill_hard()  # no shutdown, no checkpoint
        server = ServerProcess(store_dir, index_args)
        with httpx.Client(base_url=server.url, timeout=30) as http:
            assert http.get("/healthz").json()["clips"] == len(acknowledged)
            for cid in acknowledged:
                assert http.get(f"/clips/{cid}", params={"embeddings": "false"}).status_code == 200
            assert http.get("/clips/b3").status_code == 404
            again = http.post("/imagine", json={"embeddings": episode.tolist()}).json()
            assert [s["clip_id"] for s in again["segments"]] == local.clip_ids
    finally:
        server.stop()


def test_concurrent_clients_insert_and_query_consistently(tmp_path, data):
    world, clips, _ = data
    server = ServerProcess(tmp_path / "store")
    episodes = small_episodes(world, 3)
    errors: list[str] = []
    returned: set[str] = set()
    try:
        with httpx.Client(base_url=server.url, timeout=60) as http:
            http.post(
                "/clips/batch", json={"clips": [_clip_body(c, f"seed{i}") for i, c in enumerate(clips[:20])]}
            )

        def writer(k: int) -> None:
            with httpx.Client(base_url=server.url, timeout=60) as http:
                for i in range(20 + k, 120, 4):
                    r = http.post("/clips", json=_clip_body(clips[i], f"c{i}"))
                    if r.status_code != 201:
                        errors.append(r.text)

        def reader(k: int) -> None:
            with httpx.Client(base_url=server.url, timeout=60) as http:
                for j in range(6):
                    r = http.post("/imagine", json={"embeddings": episodes[(j + k) % 3].tolist()})
                    if r.status_code != 200:
                        errors.append(r.text)
                        continue
                    for seg in r.json()["segments"]:
                        returned.add(seg["clip_id"])
                        if (
                            http.get(f"/clips/{seg['clip_id']}", params={"embeddings": "false"}).status_code
                            != 200
                        ):
                            errors.append(f"returned clip {seg['clip_id']} cannot be read")

        threads = [threading.Thread(target=writer, args=(k,)) for k in range(4)]
        threads += [threading.Thread(target=reader, args=(k,)) for k in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert not errors, errors[:3]
        with httpx.Client(base_url=server.url, timeout=60) as http:
            assert http.get("/healthz").json()["clips"] == 120
            final = http.post("/imagine", json={"embeddings": episodes[0].tolist()}).json()
        with ClipStore(tmp_path / "store", read_only=True) as store:
            assert len(store) == 120
            assert [s["clip_id"] for s in final["segments"]] == imagine_demo(store, episodes[0]).clip_ids
    finally:
        server.stop()


def test_oversize_bodies_get_413_over_real_http_and_token_guards_writes(tmp_path):
    server = ServerProcess(tmp_path / "store", ("--max-body-mb", "0.25"), env={"RHYME_API_TOKEN": "tok"})
    row = [0.25] * DIM
    try:
        with httpx.Client(base_url=server.url, timeout=30) as http:
            small = {"embeddings": [row] * 8}
            assert http.post("/clips", json=small).status_code == 401
            auth = {"Authorization": "Bearer tok"}
            assert http.post("/clips", json=small, headers=auth).status_code == 201
            big = {"embeddings": [row] * 5000}  # ~ 0.5 MB
            r = http.post("/clips", json=big, headers=auth)
            assert r.status_code == 413 and "limit" in r.json()["detail"]

            def chunks():  # no Content-Length: the limit is counted while streaming
                yield b'{"embeddings": ['
                for _ in range(5000):
                    yield (str(row) + ",").encode()
                yield (str(row) + "]}").encode()

            r = http.post("/imagine", content=chunks(), headers={"content-type": "application/json", **auth})
            assert r.status_code == 413
            assert http.post("/imagine", json=small).status_code == 401
            assert http.post("/imagine", json=small, headers=auth).status_code == 200
            assert http.get("/healthz").json()["clips"] == 1
    finally:
        server.stop()


def _insert_until_stopped(
    url: str, prefix: str, seed: int, stop: threading.Event, acknowledged: list
) -> None:
    rng = np.random.default_rng(seed)
    with httpx.Client(base_url=url, timeout=10) as http:
        k = 0
        while not stop.is_set():
            cid = f"{prefix}-{k}"
            body = {"embeddings": rng.standard_normal((6, DIM)).tolist(), "id": cid}
            try:
                if http.post("/clips", json=body).status_code == 201:
                    acknowledged.append(cid)  # only what the server said is durable
            except httpx.HTTPError:
                return  # the server died under us: this one was never acknowledged
            k += 1


def test_kill_9_during_concurrent_inserts_loses_no_acknowledged_clip(tmp_path):
    store_dir = tmp_path / "store"
    acknowledged: list[str] = []
    # 3 rounds in the suite; RHYME_CRASH_ROUNDS=20 for the long run (docs/SECURITY.md).
    for round_ in range(int(os.environ.get("RHYME_CRASH_ROUNDS", "3"))):
        server = ServerProcess(store_dir, ("--dim", str(DIM)))
        stop = threading.Event()
        threads = [
            threading.Thread(
                target=_insert_until_stopped,
                args=(server.url, f"r{round_}-w{w}", 10 * round_ + w, stop, acknowledged),
            )
            for w in range(4)
        ]
        for t in threads:
            t.start()
        time.sleep(1.5)
        server.kill_hard()  # mid-flight: some requests are half done
        stop.set()
        for t in threads:
            t.join()
    server = ServerProcess(store_dir)
    try:
        with httpx.Client(base_url=server.url, timeout=30) as http:
            assert len(acknowledged) > 20
            missing = [
                c
                for c in acknowledged
                if http.get(f"/clips/{c}", params={"embeddings": "false"}).status_code != 200
            ]
            print(f"\n{len(acknowledged)} acknowledged clips over the rounds, {len(missing)} missing")
            assert missing == []
            assert http.get("/healthz").json()["clips"] >= len(acknowledged)
    finally:
        server.stop()
