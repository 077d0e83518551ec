"""/act end to end: a real ``rhyme serve`` (uvicorn) with a tiny encoder and policy, driven by the SDK.

A demonstrator video from the tiny dataset goes in; actions ``[N, 9]`` rolled out in the
MuJoCo kitchen and the completed tasks come out, equal to what the library computes in
this process. A closed-loop session is driven step by step from a local sim.
"""

from __future__ import annotations

import asyncio
import io
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

import av
import httpx
import numpy as np
import pytest
from typer.testing import CliRunner

from client import AsyncRhymeClient, Retry, RhymeAPIError, RhymeClient
from client.cli import app as client_app
from rhyme_data.video_decode import decode_video
from sim.tasks import TASK_NAMES

pytestmark = pytest.mark.slow  # a real server process or the whole pipeline (fast lane: -m 'not slow')

if TYPE_CHECKING:
    from act_fixtures import ActServer, PromptVideo

pytest_plugins = ["act_fixtures"]

STEPS = 24  # three action chunks of the tiny policy


@pytest.fixture(scope="module")
def server(serve, tiny_manifest: Path) -> ActServer:
    """Models from the manifest, the way `rhyme reproduce` output is served (its store included)."""
    return serve(
        ["--manifest", str(tiny_manifest), "--demonstrator", "sphere-easy", "--mode", "xskill+whiten"]
    )


@pytest.fixture(scope="module")
def strict_server(serve, tiny_encoder_run: Path, tiny_policy_run: Path, tmp_path_factory) -> ActServer:
    """Models by path, with small limits: 150 kB videos, 1 s session TTL, no /act queue."""
    store = tmp_path_factory.mktemp("strict") / "store"
    env = {"RHYME_MAX_VIDEO_BYTES": "150000", "RHYME_SESSION_TTL_S": "1", "RHYME_MAX_QUEUED_ROLLOUTS": "0"}
    args = ["--store", str(store), "--encoder", str(tiny_encoder_run), "--policy", str(tiny_policy_run)]
    return serve(args, env=env)


@pytest.fixture(scope="module")
def local(tiny_encoder_run: Path, tiny_policy_run: Path):
    """The same models in this process: (embed(frames), runner)."""
    from training.encoder.runner import EncoderRunner
    from training.policy.runner import PolicyRunner

    return EncoderRunner.load(tiny_encoder_run).embed, PolicyRunner.load(tiny_policy_run)


def test_health_says_what_is_loaded(server: ActServer, tiny_manifest: Path, tiny_encoder_run: Path) -> None:
    with RhymeClient(server.url) as c:
        h = c.health()
    assert h.encoder is not None and h.policy is not None
    assert Path(h.encoder["path"]) == tiny_encoder_run and h.encoder["demonstrator"] == "sphere-easy"
    assert h.policy["mode"] == "xskill+whiten" and h.policy["demonstrator"] == "sphere-easy"
    assert Path(h.policy["manifest"]) == tiny_manifest and h.policy["step"] == 4
    assert h.policy["action_dim"] == 9 and h.policy["obs_dim"] == 30 and h.dim == 256
    # No --store: the service opened the manifest's play store (relative to the manifest).
    from retrieval.store import DB_NAME

    assert (tiny_manifest.parent / "stores" / "sphere-easy" / DB_NAME).is_file()


def test_act_turns_a_demonstrator_video_into_robot_actions(
    server: ActServer, prompt_video: PromptVideo, local, tmp_path: Path
) -> None:
    embed, runner = local
    out = tmp_path / "rollout.mp4"
    with RhymeClient(server.url) as c:
        result = c.act(prompt_video.mp4, seed=0, max_steps=STEPS, save_video=out)
    assert result.actions.shape == (STEPS, 9) and result.actions.dtype == np.float32
    assert np.all(np.isfinite(result.actions)) and result.steps == STEPS
    assert set(result.completed_tasks) <= set(TASK_NAMES)
    assert result.prompt_frames == len(prompt_video.frames)
    assert {"decode", "encode", "first_chunk", "rollout", "total", "video"} <= set(result.timings_ms)
    assert result.timings_ms["first_chunk"] <= result.timings_ms["total"]
    # The MP4 is served by the service and holds the rollout (start frame + one per step).
    with av.open(str(out)) as container:
        assert sum(1 for _ in container.decode(video=0)) == STEPS + 1
    # The library in this process, fed the same decoded video, rolls out the same actions.
    frames = decode_video(prompt_video.mp4.read_bytes(), 64)
    expected = runner.rollout(embed(frames), seed=0, max_steps=STEPS)
    np.testing.assert_allclose(result.actions, expected.actions, atol=1e-3)
    assert result.completed_tasks == expected.completed_tasks


def test_act_is_deterministic_for_a_seed(server: ActServer, prompt_video: PromptVideo) -> None:
    with RhymeClient(server.url) as c:
        a = c.act(prompt_video.npz, seed=3, max_steps=8)
        b = c.act(prompt_video.frames, seed=3, max_steps=8)  # the same frames, sent as an array
        other = c.act(prompt_video.npz, seed=4, max_steps=8)
    np.testing.assert_array_equal(a.actions, b.actions)
    assert not np.array_equal(a.actions, other.actions)  # another seed: another start state
    assert a.video_url is None


def test_session_driven_step_by_step(server: ActServer, prompt_video: PromptVideo, local) -> None:
    from sim.env import FrankaKitchenEnv

    embed, runner = local
    mirror = runner.new_session(embed(decode_video(prompt_video.mp4.read_bytes(), 64)))
    env = FrankaKitchenEnv()
    obs, _ = env.reset(seed=1)
    with RhymeClient(server.url) as c:
        with c.session(prompt_video.mp4) as session:
            assert session.info.action_horizon == 8 and session.info.obs_dim == 30
            for _ in range(3):
                chunk = session.step(obs)
                assert chunk.shape == (8, 9)
                np.testing.assert_allclose(chunk, mirror.step(obs), atol=1e-3)
                for action in chunk:
                    obs, *_ = env.step(action.astype(np.float64))
            sid = session.id
        # Deleted on leaving the block: stepping it now is a 404 that says so.
        with pytest.raises(RhymeAPIError) as info:
            c.step(sid, obs)
    env.close()
    assert info.value.status == 404 and "deleted" in info.value.detail


def test_async_client_acts_and_steps(server: ActServer, prompt_video: PromptVideo) -> None:
    async def main():
        async with AsyncRhymeClient(server.url) as c:
            result = await c.act(prompt_video.mp4, max_steps=8)
            info = await c.create_session(prompt_video.npz)
            step = await c.step(info.session_id, np.zeros(30))
            await c.delete_session(info.session_id)
            return result, step

    result, step = asyncio.run(main())
    assert result.actions.shape == (8, 9) and step.actions.shape == (8, 9) and step.step == 1


def test_bad_requests_get_4xx_with_a_clear_detail(server: ActServer, prompt_video: PromptVideo) -> None:
    zero = io.BytesIO()
    np.savez(zero, frames=np.zeros((0, 64, 64, 3), np.uint8))
    with httpx.Client(base_url=server.url, timeout=60) as http:

        def act(files=None, data=None, **kw) -> httpx.Response:
            return http.post("/act", files=files, data=data, **kw)

        r = act({"video": ("prompt.mp4", b"GIF? no, plain text")})
        assert r.status_code == 415 and "not a video" in r.json()["detail"]
        r = act({"video": ("zero.npz", zero.getvalue())})
        assert r.status_code == 422 and "zero frames" in r.json()["detail"]
        r = act({"file": ("prompt.mp4", prompt_video.mp4.read_bytes())})
        assert r.status_code == 422 and "'video'" in r.json()["detail"]
        r = http.post("/act", json={"video": "prompt.mp4"})
        assert r.status_code == 415 and "multipart/form-data" in r.json()["detail"]
        video = {"video": ("prompt.npz", prompt_video.npz.read_bytes())}
        r = act(video, {"max_steps": "100000"})
        assert r.status_code == 422 and "at most 600" in r.json()["detail"]
        r = act(video, {"max_steps": "-1"})
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "max_steps"]
        r = act(video, {"speed": "fast"})
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "speed"]

        r = http.post("/act/sessions/0123456789abcdef/step", json={"observation": [0.0] * 30})
        assert r.status_code == 404 and "unknown id" in r.json()["detail"]
        r = http.delete("/act/sessions/nope")
        assert r.status_code == 404
        sid = http.post("/act/sessions", files=video).json()["session_id"]
        r = http.post(f"/act/sessions/{sid}/step", json={"observation": [0.0] * 29})
        assert r.status_code == 422 and "30 values" in r.json()["detail"] and "got 29" in r.json()["detail"]
        r = http.post(
            f"/act/sessions/{sid}/step",
            content=b'{"observation": [0.1, NaN' + b", 0.0" * 28 + b"]}",
            headers={"content-type": "application/json"},
        )
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "observation", 1]
        assert "finite" in r.json()["detail"][0]["msg"]
        r = http.post(f"/act/sessions/{sid}/step", json={"obs": [0.0] * 30})
        assert r.status_code == 422
        # The bad steps left the session usable.
        assert http.post(f"/act/sessions/{sid}/step", json={"observation": [0.0] * 30}).status_code == 200
        assert http.delete(f"/act/sessions/{sid}").json() == {"session_id": sid, "deleted": True, "steps": 1}
        r = http.get("/act/videos/" + "0" * 32)
        assert r.status_code == 404 and "rollout video" in r.json()["detail"]


def test_limits_expiry_and_busy_retries(strict_server: ActServer, prompt_video: PromptVideo) -> None:
    with RhymeClient(strict_server.url) as c:
        policy = c.health().policy
    # Loaded by path: the run itself says what it is.
    assert (
        policy is not None and policy["mode"] == "xskill+whiten" and policy["demonstrator"] == "sphere-easy"
    )
    assert policy["manifest"] is None and policy["trained_with_encoder_step"] == 3
    big = np.random.default_rng(0).integers(0, 255, size=(60, 64, 64, 3), dtype=np.uint8)  # ~740 kB
    with RhymeClient(strict_server.url, retry=Retry(attempts=1)) as c:
        with pytest.raises(RhymeAPIError) as info:
            c.act(big)
        assert info.value.status == 413 and "150000" in info.value.detail
        info_s = c.create_session(prompt_video.mp4)
        assert info_s.ttl_s == 1.0
        c.step(info_s.session_id, np.zeros(30))
        time.sleep(1.6)
        with pytest.raises(RhymeAPIError) as info:
            c.step(info_s.session_id, np.zeros(30))
        assert info.value.status == 404 and "expired" in info.value.detail

    # No queue: while one rollout runs, a second /act is turned away with 503 + Retry-After,
    # and the SDK retries it with backoff until the first is done.
    long_run: dict[str, object] = {}

    def first() -> None:
        with RhymeClient(strict_server.url) as c:
            long_run["result"] = c.act(prompt_video.mp4, max_steps=600)

    t = threading.Thread(target=first)
    t.start()
    with httpx.Client(base_url=strict_server.url, timeout=60) as http:
        deadline = time.monotonic() + 60
        while "rhyme_act_inflight 1" not in http.get("/metrics").text and time.monotonic() < deadline:
            time.sleep(0.02)
        busy = http.post(
            "/act", files={"video": ("p.mp4", prompt_video.mp4.read_bytes())}, data={"max_steps": "8"}
        )
    with RhymeClient(strict_server.url, retry=Retry(attempts=30, base=0.2, cap=1.0)) as c:
        second = c.act(prompt_video.mp4, max_steps=8)
    t.join()
    assert busy.status_code == 503 and "busy" in busy.json()["detail"] and busy.headers["retry-after"]
    assert second.actions.shape == (8, 9) and long_run["result"].steps == 600


def test_a_rollout_whose_client_leaves_is_stopped(server: ActServer, prompt_video: PromptVideo) -> None:
    stopped = 'rhyme_work_stopped_total{route="/act",when="running"} 1'
    with httpx.Client(base_url=server.url, timeout=60) as http:
        assert stopped not in http.get("/metrics").text
        try:  # a 600-step rollout with video takes seconds; the client gives up after a fraction
            http.post(
                "/act",
                files={"video": ("p.mp4", prompt_video.mp4.read_bytes())},
                data={"max_steps": "600", "return_video": "true"},
                timeout=httpx.Timeout(60, read=0.5),
            )
            pytest.fail("the rollout answered within half a second")
        except httpx.ReadTimeout:
            pass
        deadline = time.monotonic() + 60
        while stopped not in (metrics := http.get("/metrics").text):
            assert time.monotonic() < deadline, metrics
            time.sleep(0.1)
        assert "rhyme_act_inflight 0" in metrics


def test_rhyme_client_act_command(server: ActServer, prompt_video: PromptVideo, tmp_path: Path) -> None:
    actions = tmp_path / "actions.npy"
    video = tmp_path / "rollout.mp4"
    r = CliRunner().invoke(
        client_app,
        ["--url", server.url, "act", str(prompt_video.mp4), "--max-steps", "8"]
        + ["--actions-out", str(actions), "--save-video", str(video)],
    )
    assert r.exit_code == 0, r.output
    assert np.load(actions).shape == (8, 9) and video.stat().st_size > 0
    assert '"actions_shape": [\n    8,\n    9\n  ]' in r.output


def test_serve_refuses_bad_model_options_with_one_line(tiny_manifest: Path, tmp_path: Path) -> None:
    from rhyme_cli import app

    runner = CliRunner()
    cases = [
        (["--manifest", str(tiny_manifest), "--demonstrator", "nobody"], "no encoder for 'nobody'"),
        (["--manifest", str(tiny_manifest)], "needs --demonstrator"),
        (
            ["--manifest", str(tiny_manifest), "--demonstrator", "sphere-easy", "--mode", "rhyme-ot"],
            "rhyme-ot",
        ),
        (["--manifest", str(tmp_path / "missing.json"), "--demonstrator", "sphere-easy"], "does not exist"),
        (["--store", str(tmp_path / "s"), "--encoder", str(tmp_path / "no-run")], "not a directory"),
    ]
    for args, message in cases:
        r = runner.invoke(app, ["serve", *args])
        assert r.exit_code == 2 and message in r.output, (args, r.output)
