"""The service's cost and ownership limits: admission, per-client sessions, one server per store."""

from __future__ import annotations

import asyncio
import subprocess
import sys

import numpy as np
import pytest
from fastapi import HTTPException
from retrieval_fixtures import REPO, ServerProcess

from server.limits import Admission, ClientGone, raise_if_disconnected
from server.rollout_videos import RolloutVideos
from server.sessions import SessionManager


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
        await asyncio.sleep(0.01)
        with pytest.raises(HTTPException) as refused:
            async with gate.slot():
                pass
        assert gate.inflight == 2 and order == [1]
        release.set()
        await asyncio.gather(first, second)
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


def test_an_admitted_request_still_reading_its_upload_holds_no_worker() -> None:
    async def scenario() -> bool:
        gate = Admission("video uploads", running=1, queued=1)
        # A slow upload (admitted, still arriving) and another that decodes meanwhile.
        async with gate.slot(), gate.slot(), gate.turn():
            return gate.inflight == 2

    assert asyncio.run(scenario())
