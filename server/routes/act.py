"""``/act``: a demonstrator video in, robot actions out.

* ``POST /act`` rolls the loaded policy out in the MuJoCo kitchen (open loop in the sim);
* ``POST /act/sessions`` + ``.../step`` serve a caller's own robot, one action chunk per
  observation, with the prompt encoded once;
* ``GET /act/videos/{id}`` serves the MP4 of a rollout made with ``return_video``.

Decoding, phi and the rollout are CPU-bound and run in worker threads, never on the event loop.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.responses import FileResponse
from pydantic import BaseModel
from starlette.concurrency import run_in_threadpool

from retrieval.cancel import Cancelled
from retrieval.faults import is_disk_full
from server.auth import require_token
from server.errors import InvalidInput
from server.limits import ClientGone, stop_on_disconnect
from server.loading import LoadedEncoder, LoadedPolicy
from server.routes._body import body_doc, parse_body, validate_fields, video_form
from server.schemas import (
    BODY_ERRORS,
    GUARDED_ERRORS,
    ActOptions,
    ActOut,
    SessionCreated,
    SessionDeleted,
    StepIn,
    StepOut,
    error_responses,
)
from server.sessions import SessionManager
from server.state import ServiceState, get_state
from server.uploads import EncodedVideo, receive_and_encode, require_encoder, require_policy
from sim.constants import CONTROL_HZ, N_QPOS, N_ROBOT_Q

if TYPE_CHECKING:
    from training.policy.env_runner import RolloutResult

router = APIRouter(tags=["act"])
GUARDED = [Depends(require_token)]  # when a token is set (server.auth)


def _video_form_doc(options: type[BaseModel] | None = None) -> dict[str, Any]:
    """``openapi_extra`` for a multipart body: a ``video`` file plus ``options``' fields."""
    return {"requestBody": {"required": True, "content": {"multipart/form-data": video_form(options)}}}


def video_stride(max_steps: int, max_frames: int) -> int:
    """Render every n-th step so that a rollout's video has at most ``max_frames`` + 1 frames."""
    return max(1, -(-int(max_steps) // max(1, int(max_frames))))


def _client(request: Request) -> str:
    """Who a session belongs to, for the per-client cap: the peer address."""
    return request.client.host if request.client is not None else "unknown"


def _sessions(state: ServiceState) -> SessionManager:
    return state.sessions


@dataclass(frozen=True)
class ActModels:
    """The models one /act request runs with, resolved once (a 409 naming the flag when absent)."""

    encoder: LoadedEncoder
    policy: LoadedPolicy


def act_models(request: Request) -> ActModels:
    state = get_state(request)
    policy = require_policy(state)  # first: without a policy, that is what /act is missing
    return ActModels(require_encoder(state), policy)


@router.post(
    "/act",
    response_model=ActOut,
    dependencies=GUARDED,
    responses=error_responses(*BODY_ERRORS, *GUARDED_ERRORS, 409, 503),
    openapi_extra=_video_form_doc(ActOptions),
)
async def act(request: Request, models: ActModels = Depends(act_models)) -> ActOut:
    """Encode the prompt video with phi and roll the policy out in the sim from the standard start.

    Form fields: ``video`` (file), ``seed``, ``max_steps``, ``return_video``, ``video_size``.
    ``timings_ms.first_chunk`` counts from the moment the upload was received.
    """
    state, policy = get_state(request), models.policy
    if (policy.obs_dim, policy.action_dim) != (N_QPOS, N_ROBOT_Q):
        raise HTTPException(
            status_code=409,
            detail=f"this policy drives a robot with a {policy.obs_dim}-d observation and "
            f"{policy.action_dim}-d actions, not the simulated kitchen ({N_QPOS} / {N_ROBOT_Q}): "
            "drive your robot with /act/sessions instead",
        )
    settings = state.settings

    def options_of(fields: dict[str, str]) -> ActOptions:
        options = validate_fields(ActOptions, fields)
        max_steps = options.max_steps or settings.default_act_steps
        if max_steps > settings.max_act_steps:
            raise InvalidInput(
                f"max_steps is {max_steps}; this server allows at most {settings.max_act_steps}"
            )
        return options

    # Admission before reading the upload: a full queue costs the caller one small request.
    async with state.acts.slot():
        options, encoded = await receive_and_encode(request, "POST /act", options_of, encoder=models.encoder)
        max_steps = options.max_steps or settings.default_act_steps
        async with state.acts.turn():
            started = time.perf_counter()
            try:
                async with stop_on_disconnect(request) as gone:
                    result = await run_in_threadpool(
                        _rollout, state, policy, options, encoded, max_steps, gone
                    )
            except Cancelled:  # the caller left mid-rollout: the rest of it was not run
                raise ClientGone(request, "running") from None
    state.metrics.rollout_time.observe(result.timings_ms["total"] / 1e3)
    timings = _act_timings(encoded, started, result.timings_ms)
    url, video_error = None, None
    if result.frames is not None:
        t0 = time.perf_counter()
        url, video_error = await _keep_video(request, state, result.frames, max_steps)
        timings["video"] = (time.perf_counter() - t0) * 1e3
    state.metrics.act_steps.inc(int(result.steps))
    actions = np.asarray(result.actions, dtype=np.float32).reshape(-1, policy.action_dim)
    return ActOut(
        actions=actions.tolist(),
        completed_tasks=list(result.completed_tasks),
        steps=int(result.steps),
        seed=options.seed,
        prompt_frames=int(encoded.frames),
        timings_ms=timings,
        video_url=url,
        video_error=video_error,
    )


def _rollout(
    state: ServiceState,
    policy: LoadedPolicy,
    options: ActOptions,
    encoded: EncodedVideo,
    max_steps: int,
    gone: threading.Event,
) -> RolloutResult:
    """The rollout, in a worker thread; stops at the next chunk once the caller has gone."""

    def on_chunk(index: int, actions: np.ndarray) -> None:
        if gone.is_set():
            raise Cancelled("stopped: the client of this rollout disconnected")

    render = (options.video_size or state.settings.act_render_size) if options.return_video else None
    return policy.runner.rollout(
        encoded.embeddings,
        seed=options.seed,
        max_steps=max_steps,
        render_size=render,
        on_chunk=on_chunk,
        render_every=video_stride(max_steps, state.settings.max_act_video_frames),
    )


def _act_timings(encoded: EncodedVideo, started: float, rollout_ms: dict[str, float]) -> dict[str, float]:
    """The request's timings from the rollout's own: ``wait`` is the time queued for a rollout
    place; ``first_chunk`` and ``total`` count from the moment the upload was received."""
    before = (started - encoded.received_at) * 1e3  # decode + encode + wait
    return {
        "decode": encoded.decode_ms,
        "encode": encoded.encode_ms,
        "wait": max(0.0, before - encoded.decode_ms - encoded.encode_ms),
        "first_chunk": before + rollout_ms["first_chunk"],
        "policy": rollout_ms["policy"],
        "physics": rollout_ms["physics"],
        "render": rollout_ms["render"],
        "rollout": rollout_ms["total"],
        "total": before + rollout_ms["total"],
    }


async def _keep_video(
    request: Request, state: ServiceState, frames: np.ndarray, max_steps: int
) -> tuple[str | None, str | None]:
    """The rollout video's URL, or why it was not kept (a full disk is the caller's news, not a 500)."""
    fps = CONTROL_HZ / video_stride(max_steps, state.settings.max_act_video_frames)
    try:
        vid = await run_in_threadpool(state.videos.add, frames, fps)
    except OSError as exc:
        if not is_disk_full(exc):
            raise
        state.metrics.videos_unsaved.inc()
        return (
            None,
            f"the rollout video was not kept: no space left in {state.videos.folder} ({exc.strerror})",
        )
    return str(request.url_for("act_video", video_id=vid)), None


@router.get(
    "/act/videos/{video_id}",
    name="act_video",
    response_class=FileResponse,
    responses={200: {"content": {"video/mp4": {}}}, **error_responses(404, 422)},
)
def act_video(video_id: str, request: Request) -> FileResponse:
    """The MP4 of a rollout made with ``return_video=true`` (kept for a while, then deleted)."""
    videos = get_state(request).videos
    return FileResponse(videos.path(video_id), media_type="video/mp4", filename=f"rollout-{video_id[:8]}.mp4")


@router.post(
    "/act/sessions",
    status_code=201,
    response_model=SessionCreated,
    dependencies=GUARDED,
    responses=error_responses(*BODY_ERRORS, *GUARDED_ERRORS, 409, 429, 503),
    openapi_extra=_video_form_doc(),
)
async def create_session(request: Request, models: ActModels = Depends(act_models)) -> SessionCreated:
    """Open a closed-loop session: the ``video`` prompt is encoded once; then step it with observations."""
    state, policy = get_state(request), models.policy

    def no_fields(fields: dict[str, str]) -> None:
        if fields:
            raise InvalidInput(
                f"POST /act/sessions takes only the 'video' file; unexpected fields {sorted(fields)}"
            )

    _, encoded = await receive_and_encode(request, "POST /act/sessions", no_fields, encoder=models.encoder)
    try:
        policy_session = policy.runner.new_session(encoded.embeddings)
    except ValueError as exc:
        raise InvalidInput(f"the policy cannot take this prompt: {exc}") from None
    sessions = _sessions(state)
    s = sessions.create(policy_session, encoded.frames, owner=_client(request))
    return SessionCreated(
        session_id=s.session_id,
        expires_at=sessions.expires_at(s),
        ttl_s=sessions.ttl_s,
        prompt_frames=encoded.frames,
        obs_dim=policy.obs_dim,
        action_dim=policy.action_dim,
        action_horizon=int(policy.runner.cfg.action_horizon),
        timings_ms={"decode": encoded.decode_ms, "encode": encoded.encode_ms},
    )


@router.post(
    "/act/sessions/{session_id}/step",
    response_model=StepOut,
    dependencies=GUARDED,
    responses=error_responses(*BODY_ERRORS, *GUARDED_ERRORS, 404, 409),
    openapi_extra=body_doc(StepIn),
)
async def step_session(session_id: str, request: Request) -> StepOut:
    """The next action chunk for the robot's current ``observation`` (30 floats, D4RL qpos layout)."""
    state = get_state(request)
    policy = require_policy(state)
    body = await parse_body(request, StepIn)
    obs = np.asarray(body.observation, dtype=np.float32)
    if obs.shape != (policy.obs_dim,):
        layout = (
            " (the D4RL qpos layout: 9 robot joints, then 21 object positions)"
            if policy.obs_dim == N_QPOS
            else ""
        )
        raise InvalidInput(f"observation must have {policy.obs_dim} values{layout}, got {obs.size}")
    return await run_in_threadpool(_step, state, session_id, obs)


def _step(state: ServiceState, session_id: str, obs: np.ndarray) -> StepOut:
    sessions = _sessions(state)
    with sessions.use(session_id) as s:
        t0 = time.perf_counter()
        try:
            chunk = np.asarray(s.policy_session.step(obs), dtype=np.float32)
        except ValueError as exc:  # the policy's own input check
            raise InvalidInput(f"the policy cannot take this observation: {exc}") from None
        elapsed = time.perf_counter() - t0
        s.steps += 1
        steps = s.steps
    if not np.all(np.isfinite(chunk)):  # a policy fault, not the caller's
        raise HTTPException(status_code=500, detail="the policy produced non-finite actions")
    state.metrics.step_time.observe(elapsed)
    state.metrics.session_chunks.inc()
    return StepOut(
        actions=chunk.reshape(-1, chunk.shape[-1]).tolist(),
        step=steps,
        expires_at=sessions.expires_at(s),
        timings_ms={"policy": elapsed * 1e3},
    )


@router.delete(
    "/act/sessions/{session_id}",
    response_model=SessionDeleted,
    dependencies=GUARDED,
    responses=error_responses(*GUARDED_ERRORS, 404, 422),
)
def delete_session(session_id: str, request: Request) -> SessionDeleted:
    s = _sessions(get_state(request)).delete(session_id)
    return SessionDeleted(session_id=session_id, steps=s.steps)
