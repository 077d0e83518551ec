"""The SDK and ``rhyme-client`` against a real ``rhyme serve`` (uvicorn) with a tiny encoder loaded."""

from __future__ import annotations

import asyncio
import json
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

import httpx
import numpy as np
import pytest
from retrieval_fixtures import free_port
from typer.testing import CliRunner

from client import AsyncRhymeClient, Clip, Retry, RhymeAPIError, RhymeClient, RhymeConnectionError, Segment
from client.cli import app as client_app

pytestmark = pytest.mark.slow  # a real server process or the whole pipeline (fast lane: -m 'not slow')

if TYPE_CHECKING:
    from act_fixtures import ActServer, PromptVideo

pytest_plugins = ["act_fixtures"]

FAST_RETRY = Retry(attempts=2, base=0.05, cap=0.1)


@pytest.fixture(scope="module")
def server(serve, tiny_encoder_run: Path, tmp_path_factory: pytest.TempPathFactory) -> ActServer:
    store = tmp_path_factory.mktemp("client-store") / "store"
    return serve(["--store", str(store), "--encoder", str(tiny_encoder_run)])


@pytest.fixture(scope="module")
def phi(tiny_encoder_run: Path):
    from training.encoder.runner import EncoderRunner

    return EncoderRunner.load(tiny_encoder_run)


def test_health_reports_the_encoder_and_no_policy(server: ActServer, tiny_encoder_run: Path) -> None:
    with RhymeClient(server.url) as c:
        h = c.health()
    assert h.status == "ok" and h.dim == 256 and h.policy is None
    assert h.encoder is not None and Path(h.encoder["path"]) == tiny_encoder_run
    assert h.encoder["step"] == 3 and h.encoder["image_size"] == 64


def test_clip_round_trip_and_errors_carry_the_servers_detail(server: ActServer) -> None:
    rng = np.random.default_rng(0)
    emb = rng.standard_normal((12, 256))
    with RhymeClient(server.url) as c:
        cid = c.add_clip(emb, task="kettle", meta={"source": "sdk"})
        clip = c.get_clip(cid)
        assert clip.task == "kettle" and clip.meta == {"source": "sdk"} and clip.embeddings is not None
        np.testing.assert_allclose(
            clip.embeddings, emb / np.linalg.norm(emb, axis=1, keepdims=True), atol=1e-5
        )
        ids = c.add_clips(
            [rng.standard_normal((8, 256)), {"embeddings": rng.standard_normal((9, 256)), "id": "b1"}]
        )
        assert len(ids) == 2 and ids[1] == "b1"
        assert c.delete_clip("b1") is True
        with pytest.raises(RhymeAPIError) as info:
            c.get_clip("b1")
        assert info.value.status == 404 and "b1" in str(info.value.detail)
        with pytest.raises(RhymeAPIError) as info:
            c.add_clip(rng.standard_normal((4, 17)))  # the store is 256-dim
        assert info.value.status == 422 and "256" in str(info.value)


def test_video_clip_is_embedded_like_the_library(server: ActServer, prompt_video: PromptVideo, phi) -> None:
    local = phi.embed(prompt_video.frames)
    with RhymeClient(server.url) as c:
        cid = c.add_clip(video=prompt_video.frames, task="prompt", id="video-npz")  # uint8 frames -> .npz
        clip = c.get_clip(cid)
        assert clip.n_frames == len(prompt_video.frames)
        np.testing.assert_allclose(clip.embeddings, local, atol=1e-4)
        mp4_id = c.add_clip(video=prompt_video.mp4, demonstrator="sphere-easy")
        mp4_clip = c.get_clip(mp4_id, embeddings=False)
        assert mp4_clip.n_frames == len(prompt_video.frames) and mp4_clip.demonstrator == "sphere-easy"
        by_video = c.imagine(video=prompt_video.npz, segments=2, frames_per_segment=10)
        # An /imagine video is the robot's: embedded (and whitened) as "robot".
        by_embeddings = c.imagine(phi.embed(prompt_video.frames, "robot"), segments=2, frames_per_segment=10)
    assert by_video.clip_ids == by_embeddings.clip_ids
    np.testing.assert_allclose(
        [s.distance for s in by_video.segments], [s.distance for s in by_embeddings.segments], atol=1e-4
    )
    assert {"decode", "encode", "search"} <= set(by_video.timings_ms)


def test_a_video_of_an_embodiment_the_encoder_cannot_whiten_is_a_clear_422(
    server: ActServer, prompt_video: PromptVideo
) -> None:
    """The tiny encoder whitens per embodiment (robot, sphere-easy): a stranger's video is refused."""
    with RhymeClient(server.url) as c, pytest.raises(RhymeAPIError) as info:
        c.add_clip(video=prompt_video.mp4, demonstrator="human-7")
    assert info.value.status == 422
    assert "human-7" in str(info.value.detail) and "sphere-easy" in str(info.value.detail)


def test_embodiment_is_a_deprecated_name_of_demonstrator(server: ActServer) -> None:
    rng = np.random.default_rng(2)
    with RhymeClient(server.url) as c:
        with pytest.warns(DeprecationWarning, match="use demonstrator") as caught:
            cid = c.add_clip(rng.standard_normal((8, 256)), embodiment="sphere-hard")
        assert caught[0].filename == __file__  # the warning names the caller's line
        clip = c.get_clip(cid, embeddings=False)
        assert clip.demonstrator == clip.embodiment == "sphere-hard"
        with pytest.raises(TypeError, match="not both"):
            c.add_clip(rng.standard_normal((8, 256)), demonstrator="a", embodiment="b")
        with pytest.warns(DeprecationWarning):
            (bid,) = c.add_clips([{"embeddings": rng.standard_normal((8, 256)), "embodiment": "human"}])
        assert c.get_clip(bid, embeddings=False).demonstrator == "human"
        seg = c.imagine(rng.standard_normal((8, 256)), segments=1, frames_per_segment=8).segments[0]
        assert seg.embodiment == seg.demonstrator
    # An older server's answers name it embodiment.
    old = {
        "id": "x",
        "task": None,
        "embodiment": "human",
        "meta": {},
        "n_frames": 1,
        "dim": 2,
        "created_at": 0.0,
    }
    assert Clip.from_json(old).demonstrator == "human"
    seg_doc = {
        "start": 0,
        "end": 4,
        "clip_id": "x",
        "distance": 0.1,
        "candidates_scored": 3,
        "certified": True,
    }
    assert Segment.from_json(
        {**seg_doc, "task": None, "embodiment": "human", "clip_frames": 30}
    ).demonstrator == ("human")

    async def deprecated_async() -> str:
        async with AsyncRhymeClient(server.url) as ac:
            return await ac.add_clip(rng.standard_normal((8, 256)), embodiment="sphere-easy")

    with pytest.warns(DeprecationWarning):
        aid = asyncio.run(deprecated_async())
    with RhymeClient(server.url) as c:
        assert c.get_clip(aid, embeddings=False).demonstrator == "sphere-easy"


def test_bad_uploads_get_4xx_with_a_clear_detail(server: ActServer, tmp_path: Path) -> None:
    text = tmp_path / "notes.mp4"
    text.write_text("this is not a video")
    empty = tmp_path / "empty.npz"
    np.savez(empty, frames=np.zeros((0, 64, 64, 3), np.uint8))
    with RhymeClient(server.url) as c:
        with pytest.raises(RhymeAPIError) as info:
            c.add_clip(video=text)
        assert info.value.status == 415 and "not a video" in info.value.detail
        with pytest.raises(RhymeAPIError) as info:
            c.imagine(video=empty)
        assert info.value.status == 422 and "zero frames" in info.value.detail
        # No policy on this server: /act says what to start it with.
        with pytest.raises(RhymeAPIError) as info:
            c.act(text)
        assert info.value.status == 409 and "--policy" in info.value.detail
        with pytest.raises(RhymeAPIError) as info:
            c.create_session(text)
        assert info.value.status == 409
    with httpx.Client(base_url=server.url) as http:
        r = http.post("/clips", files={"upload": ("x.mp4", b"data")})
        assert r.status_code == 422 and "'video'" in r.json()["detail"]
        r = http.post("/imagine", files={"video": ("p.npz", empty.read_bytes())}, data={"segments": "many"})
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "segments"]


def test_async_client_matches_the_sync_one(server: ActServer, prompt_video: PromptVideo) -> None:
    async def main() -> tuple:
        async with AsyncRhymeClient(server.url) as c:
            h = await c.health()
            cid = await c.add_clip(video=prompt_video.mp4, task="async")
            clip = await c.get_clip(cid, embeddings=False)
            res = await c.imagine(video=prompt_video.mp4, segments=2, frames_per_segment=10)
            try:
                await c.get_clip("missing-clip")
            except RhymeAPIError as exc:
                err = exc
            assert await c.delete_clip(cid)
            return h, clip, res, err

    h, clip, res, err = asyncio.run(main())
    assert h.encoder is not None and clip.task == "async" and len(res.segments) == 2
    assert err.status == 404 and "missing-clip" in str(err.detail)
    with RhymeClient(server.url) as c:
        assert c.imagine(video=prompt_video.mp4, segments=2, frames_per_segment=10).clip_ids == res.clip_ids


def test_connection_errors_are_retried_until_the_server_is_up(serve, tmp_path: Path) -> None:
    port = free_port()
    with RhymeClient(f"http://127.0.0.1:{port}", retry=FAST_RETRY) as c, pytest.raises(RhymeConnectionError):
        c.health()  # nothing listens: fails after 2 attempts
    started = threading.Event()

    def start_later() -> None:
        time.sleep(1.0)
        started.set()
        serve(["--store", str(tmp_path / "store")], port=port)

    t = threading.Thread(target=start_later)
    t.start()
    try:
        with RhymeClient(f"http://127.0.0.1:{port}", retry=Retry(attempts=40, base=0.25, cap=2.0)) as c:
            h = c.health()  # refused at first, then answered once the server is up
        assert started.is_set() and h.status == "ok"
    finally:
        t.join()


def test_rhyme_client_command(server: ActServer, tmp_path: Path, prompt_video: PromptVideo) -> None:
    runner = CliRunner()
    base = ["--url", server.url]
    r = runner.invoke(client_app, [*base, "health"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["encoder"]["dim"] == 256
    rng = np.random.default_rng(1)
    npz = tmp_path / "clips.npz"
    np.savez(
        npz,
        **{
            "play/sphere-easy/clip_000000": rng.standard_normal((10, 256)),
            "b": rng.standard_normal((6, 256)),
        },
    )
    r = runner.invoke(
        client_app,
        [*base, "add-clips", str(npz), "--task", "cli", "--keys-as-ids", "--demonstrator", "sphere-easy"],
    )
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["ids"] == ["play:sphere-easy:clip_000000", "b"]
    r = runner.invoke(client_app, [*base, "add-clips", str(npz), "--embodiment", "human"])  # deprecated name
    assert r.exit_code == 0, r.output
    with RhymeClient(server.url) as c:
        assert c.get_clip("b", embeddings=False).demonstrator == "sphere-easy"
        assert c.get_clip(json.loads(r.output)["ids"][0], embeddings=False).demonstrator == "human"
    r = runner.invoke(client_app, [*base, "imagine", "--video", str(prompt_video.mp4), "--segments", "2"])
    assert r.exit_code == 0, r.output
    assert len(json.loads(r.output)["segments"]) == 2
    r = runner.invoke(
        client_app, [*base, "imagine", "--embeddings", str(npz), "--key", "b", "--segments", "1"]
    )
    assert r.exit_code == 0, r.output
    r = runner.invoke(client_app, [*base, "act", str(prompt_video.mp4)])
    assert r.exit_code == 1 and "409" in r.output and "policy" in r.output


def test_a_folder_of_videos_goes_into_the_store_once(
    server: ActServer, tmp_path: Path, phi, tiny_encoder_run: Path
) -> None:
    """`rhyme-client add-clips --videos DIR --labels FILE`: a rerun adds nothing twice.

    "human" is a new embodiment for the (whitening) encoder: `rhyme encoder whiten` fits it from
    the same folder first, and the running server picks the statistics up without a restart.
    """
    from rhyme_data.video import write_video

    folder = tmp_path / "videos"
    folder.mkdir()
    rng = np.random.default_rng(3)
    for i in range(4):
        write_video(folder / f"h{i}.mp4", rng.integers(0, 255, (12, 64, 64, 3), dtype=np.uint8))
    labels = tmp_path / "labels.csv"
    labels.write_text(
        "file,tasks\nh0.mp4,kettle\nh1.mp4,microwave;kettle\nh2.mp4,light switch\n"
    )  # none for h3
    args = [
        "--url",
        server.url,
        "add-clips",
        "--videos",
        str(folder),
        "--labels",
        str(labels),
        "--demonstrator",
        "human",
    ]
    from rhyme_cli import app as rhyme_app

    runner = CliRunner()
    fit = runner.invoke(
        rhyme_app,
        ["encoder", "whiten", "--encoder", str(tiny_encoder_run), "--videos", str(folder)]
        + ["--embodiment", "human", "--quiet"],
    )
    assert fit.exit_code == 0 and "human: whitening fitted on" in fit.output, fit.output
    first = runner.invoke(client_app, args)
    summary = json.loads(first.output[first.output.index("{") : first.output.rindex("}") + 1])
    assert first.exit_code == 1 and summary["added"] == 3
    assert summary["refused"] == [{"file": "h3.mp4", "why": "no labels row for it"}]
    second = runner.invoke(client_app, args)
    again = json.loads(second.output[second.output.index("{") : second.output.rindex("}") + 1])
    assert (again["added"], again["already_stored"]) == (0, 3)
    with RhymeClient(server.url) as c:  # the server embedded each one; the id is the content's
        import hashlib

        data = (folder / "h1.mp4").read_bytes()
        clip = c.get_clip("v-" + hashlib.sha256(data).hexdigest()[:40])
    assert clip.task == "microwave + kettle" and clip.demonstrator == "human"
    assert clip.meta == {"source": "h1.mp4", "tasks": ["microwave", "kettle"]}
