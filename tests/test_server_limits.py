"""The service's cost and ownership limits: admission, per-client sessions, one server per store."""

from __future__ import annotations

import asyncio
import json
import socket
import subprocess
import sys
import time
from collections.abc import Awaitable, Callable
from typing import TypeVar

import httpx
import numpy as np
import pytest
from fastapi import HTTPException
from retrieval_fixtures import REPO, ServerProcess

from server.limits import Admission, ClientGone, raise_if_disconnected
from server.rollout_videos import RolloutVideos
from server.sessions import SessionManager

# Every wait below is bounded: a regressed gate (a turn never handed on, a full queue that
# blocks instead of refusing) then fails the test in seconds instead of hanging the suite.
WAIT_S = 5.0
T = TypeVar("T")


async def _bounded(awaitable: Awaitable[T], what: str) -> T:
    """``awaitable``'s result, or a test failure naming ``what`` after ``WAIT_S``."""
    try:
        return await asyncio.wait_for(awaitable, WAIT_S)
    except TimeoutError:
        pytest.fail(f"admission hung: {what} did not finish within {WAIT_S:g} s")


async def _until(condition: Callable[[], bool], what: str) -> None:
    """Poll ``condition()`` on the event loop until it holds, at most ``WAIT_S``."""
    deadline = asyncio.get_running_loop().time() + WAIT_S
    while not condition():
        if asyncio.get_running_loop().time() > deadline:
            pytest.fail(f"admission hung: {what} within {WAIT_S:g} s")
        await asyncio.sleep(0.005)


@pytest.mark.timeout(30)
def test_admission_runs_some_queues_some_and_refuses_the_rest_with_retry_after() -> None:
    async def scenario() -> tuple[list[int], HTTPException]:
        gate = Admission("searches", running=1, queued=1, retry_after_s=3)
        release = asyncio.Event()
        order: list[int] = []

        async def job(i: int) -> None:
            async with gate.slot(), gate.turn():
                order.append(i)
                await release.wait()

        first = asyncio.create_task(job(1))
        second = asyncio.create_task(job(2))  # queued behind the first
        try:
            await _until(lambda: gate.inflight == 2 and order == [1], "one job running and one queued")

            async def third() -> None:
                async with gate.slot():
                    pass

            with pytest.raises(HTTPException) as refused:
                await _bounded(third(), "a request beyond running + queued")
            assert gate.inflight == 2 and order == [1]
            release.set()
            await _bounded(asyncio.gather(first, second), "the queued job after the first released its turn")
        finally:
            for task in (first, second):
                task.cancel()  # no-op once done; a hung job must not outlive the test
        assert gate.inflight == 0
        return order, refused.value

    order, refused = asyncio.run(scenario())
    assert order == [1, 2]
    assert refused.status_code == 503 and refused.headers == {"Retry-After": "3"}
    assert "1 + 1 queued" in refused.detail


def test_work_is_skipped_once_the_client_has_gone() -> None:
    class Gone:
        method, url = "POST", type("U", (), {"path": "/imagine"})()

        async def is_disconnected(self) -> bool:
            return True

    with pytest.raises(ClientGone, match="/imagine"):
        asyncio.run(raise_if_disconnected(Gone()))  # type: ignore[arg-type]


def test_one_client_cannot_take_every_session() -> None:
    sessions = SessionManager(ttl_s=60, max_sessions=4, max_per_client=2)
    for _ in range(2):
        sessions.create(object(), 10, owner="10.0.0.1")
    with pytest.raises(HTTPException) as info:
        sessions.create(object(), 10, owner="10.0.0.1")
    assert info.value.status_code == 429 and "per-client" in info.value.detail
    sessions.create(object(), 10, owner="10.0.0.2")  # another client still gets one
    assert len(sessions) == 3


def test_rollout_videos_a_crash_left_behind_are_removed_on_start(tmp_path) -> None:
    folder = tmp_path / "act-videos"
    folder.mkdir()
    (folder / ("ab" * 16 + ".mp4")).write_bytes(b"old")
    (folder / ".cd.tmp.mp4").write_bytes(b"half written")
    videos = RolloutVideos(folder, ttl_s=60, max_count=4)
    assert not list(folder.iterdir())
    vid = videos.add(np.zeros((3, 16, 16, 3), dtype=np.uint8))
    assert videos.path(vid).is_file()
    videos.close()
    assert not list(folder.iterdir())


@pytest.mark.slow
def test_a_second_server_on_one_store_exits_with_a_clear_error(tmp_path) -> None:
    server = ServerProcess(tmp_path / "store")
    try:
        second = subprocess.run(
            [
                sys.executable,
                "-c",
                "from rhyme_cli import app; app()",
                "serve",
                "--store",
                str(tmp_path / "store"),
                "--port",
                "1",
            ],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert second.returncode == 2
        assert "already open for writing" in second.stderr and f"pid {server.proc.pid}" in second.stderr
    finally:
        server.stop()


def test_long_rollout_videos_are_rendered_at_a_stride() -> None:
    from server.routes.act import video_stride

    assert video_stride(16, 100) == 1  # short rollouts keep every step
    assert video_stride(400, 100) == 4 and video_stride(600, 100) == 6
    assert video_stride(401, 100) == 5  # never more than max_frames (+ the start frame)


@pytest.mark.timeout(30)
def test_an_admitted_request_still_reading_its_upload_holds_no_worker() -> None:
    async def scenario() -> bool:
        gate = Admission("video uploads", running=1, queued=1)

        # A slow upload (admitted, still arriving) and another that decodes meanwhile.
        async def both() -> bool:
            async with gate.slot(), gate.slot(), gate.turn():
                return gate.inflight == 2

        return await _bounded(both(), "a turn while another admitted request holds only a slot")

    assert asyncio.run(scenario())


def _read_until_closed(sock: socket.socket, timeout: float) -> bytes:
    sock.settimeout(timeout)
    chunks = []
    try:
        while chunk := sock.recv(65536):
            chunks.append(chunk)
    except TimeoutError:
        chunks.append(b"<still open>")
    return b"".join(chunks)


@pytest.mark.slow
def test_slow_headers_and_slow_bodies_get_408_and_the_connection_closed(tmp_path) -> None:
    """Slowloris: headers trickled, a body that never completes, an idle kept-alive connection."""
    env = {"RHYME_HEADER_TIMEOUT_S": "1", "RHYME_BODY_TIMEOUT_S": "1"}
    server = ServerProcess(tmp_path / "store", ("--dim", "4"), env=env)
    try:
        address = ("127.0.0.1", server.port)
        with socket.create_connection(address) as partial:  # headers never finished
            partial.sendall(b"POST /clips HTTP/1.1\r\nHost: x\r\n")
            reply = _read_until_closed(partial, 5)
        assert reply.startswith(b"HTTP/1.1 408") and b"headers" in reply, reply
        with socket.create_connection(address) as idle:  # connected, never sent a byte
            assert _read_until_closed(idle, 5).startswith(b"HTTP/1.1 408")

        with socket.create_connection(address) as slow_body:
            slow_body.sendall(
                b"POST /clips HTTP/1.1\r\nHost: x\r\ncontent-type: application/json\r\n"
                b'content-length: 1000\r\n\r\n{"embeddings": ['
            )
            reply = _read_until_closed(slow_body, 5)
        assert reply.startswith(b"HTTP/1.1 408") and b"request body not complete" in reply, reply

        with socket.create_connection(address) as kept:  # one good request, then a stalled one
            kept.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
            kept.settimeout(5)
            assert kept.recv(65536).startswith(b"HTTP/1.1 200")
            kept.sendall(b"GET /healthz HTTP/1.1\r\n")
            assert b"408 Request Timeout" in _read_until_closed(kept, 5)
        assert httpx.get(server.url + "/healthz").status_code == 200  # the server is unharmed
    finally:
        server.stop()


@pytest.mark.slow
def test_a_search_whose_client_leaves_is_stopped_part_way(tmp_path) -> None:
    """A search of tens of seconds is stopped when its client disconnects, not run to the end."""
    server = ServerProcess(tmp_path / "store", ("--dim", "8"), env={"RHYME_MAX_TCC_WORK": str(10**12)})
    try:
        rng = np.random.default_rng(0)
        clips = [{"embeddings": rng.standard_normal((10, 8)).round(3).tolist()} for _ in range(6000)]
        assert httpx.post(server.url + "/clips/batch", json={"clips": clips}, timeout=120).status_code == 201
        query = {
            "embeddings": rng.standard_normal((960, 8)).round(3).tolist(),
            "segments": 32,
            "frames_per_segment": 30,
            "metric": "tcc",
            "exact": True,
        }
        body = json.dumps(query).encode()
        with socket.create_connection(("127.0.0.1", server.port)) as client:
            client.sendall(
                b"POST /imagine HTTP/1.1\r\nHost: x\r\ncontent-type: application/json\r\n"
                + b"content-length: %d\r\n\r\n" % len(body)
                + body
            )
            time.sleep(1.5)  # the search is under way; the client gives up
        stopped = 'rhyme_work_stopped_total{route="/imagine",when="running"} 1'
        deadline = time.monotonic() + 60
        while stopped not in (metrics := httpx.get(server.url + "/metrics").text):
            assert time.monotonic() < deadline, metrics
            time.sleep(0.2)
        small = {"embeddings": rng.standard_normal((40, 8)).tolist(), "segments": 2}
        assert httpx.post(server.url + "/imagine", json=small, timeout=30).status_code == 200
    finally:
        server.stop()
