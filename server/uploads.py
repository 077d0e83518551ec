"""Video uploads shared by ``/clips``, ``/imagine`` and ``/act``: read the multipart form,
decode the file, embed it with the loaded phi."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from fastapi import HTTPException, Request
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile

from rhyme_data.video_decode import VideoLimits, decode_video
from server.limits import raise_if_disconnected
from server.loading import LoadedEncoder, LoadedPolicy
from server.settings import Settings
from server.state import ServiceState

VIDEO_FIELD = "video"
MAX_FORM_FIELDS = 32
T = TypeVar("T")


@dataclass
class VideoUpload:
    data: bytes
    filename: str | None
    fields: dict[str, str]  # the form's other (text) fields


@dataclass
class EncodedVideo:
    embeddings: np.ndarray  # float32 [T, D]
    frames: int
    decode_ms: float
    encode_ms: float
    received_at: float = 0.0  # perf_counter() when the upload had been read
    thumbnail: np.ndarray | None = None  # a few frames side by side (server/thumbnails.py)


def is_multipart(request: Request) -> bool:
    return request.headers.get("content-type", "").lower().startswith("multipart/form-data")


def require_encoder(state: ServiceState) -> LoadedEncoder:
    if state.encoder is None:
        raise HTTPException(
            status_code=409,
            detail="video uploads need an encoder, and none is loaded: start the service with "
            "--encoder RUN or --manifest FILE --demonstrator NAME (or send embeddings as JSON)",
        )
    return state.encoder


def require_policy(state: ServiceState) -> LoadedPolicy:
    if state.policy is None:
        raise HTTPException(
            status_code=409,
            detail="/act needs a policy, and none is loaded: start the service with --policy RUN "
            "(and --encoder RUN) or --manifest FILE --demonstrator NAME [--mode MODE]",
        )
    return state.policy


def video_limits(settings: Settings) -> VideoLimits:
    return VideoLimits(
        max_bytes=settings.max_video_bytes,
        max_frames=settings.max_video_frames,
        max_side=settings.max_video_side,
        max_decoded_bytes=settings.max_decoded_bytes,
        max_decoded_frames=settings.max_decoded_frames,
        max_decoded_pixels=settings.max_decoded_pixels,
        max_decode_cpu_s=settings.max_decode_cpu_s,
        fps=settings.video_fps,
    )


async def read_video_form(request: Request, route: str) -> VideoUpload:
    """The uploaded file (field ``video``) and the other form fields; 4xx for a bad form."""
    if not is_multipart(request):
        raise HTTPException(
            status_code=415,
            detail=f"{route} takes multipart/form-data with a file field '{VIDEO_FIELD}' "
            f"(got content-type {request.headers.get('content-type') or 'none'!r})",
        )
    limit = get_limit(request)
    form = await request.form(max_files=1, max_fields=MAX_FORM_FIELDS)
    try:
        upload = form.get(VIDEO_FIELD)
        if not isinstance(upload, UploadFile):
            raise HTTPException(
                status_code=422,
                detail=f"the multipart body needs a file field '{VIDEO_FIELD}' (the demonstrator video)",
            )
        fields: dict[str, str] = {}
        for key, value in form.multi_items():
            if key == VIDEO_FIELD:
                continue
            if not isinstance(value, str):
                raise HTTPException(status_code=422, detail=f"form field {key!r} must be text, not a file")
            fields[key] = value
        if upload.size is not None and upload.size > limit:
            raise HTTPException(
                status_code=413, detail=f"the video file is {upload.size} bytes; the limit is {limit} bytes"
            )
        data = await upload.read()
    finally:
        await form.close()
    return VideoUpload(data, upload.filename, fields)


def get_limit(request: Request) -> int:
    return int(request.app.state.rhyme.settings.max_video_bytes)


def encode_upload(
    state: ServiceState, encoder: LoadedEncoder, upload: VideoUpload, embodiment: str | None = None
) -> EncodedVideo:
    """Decode and embed (CPU-bound: call it from a worker thread).

    ``embodiment`` is who recorded the video ("robot" or a demonstrator; default: the one the
    service serves), for an encoder that whitens per embodiment.
    """
    t0 = time.perf_counter()
    frames = decode_video(upload.data, encoder.image_size, video_limits(state.settings), upload.filename)
    t1 = time.perf_counter()
    embeddings = encoder.embed(frames, embodiment)
    t2 = time.perf_counter()
    state.metrics.videos_decoded.inc()
    from server.thumbnails import strip

    return EncodedVideo(embeddings, len(frames), (t1 - t0) * 1e3, (t2 - t1) * 1e3, thumbnail=strip(frames))


def check_embodiment(encoder: LoadedEncoder, embodiment: str | None) -> None:
    """422 before any decoding when the encoder cannot embed this embodiment's videos."""
    who = encoder.recorder(embodiment)
    if not encoder.runner.knows(who):
        raise HTTPException(
            status_code=422,
            detail=f"the encoder whitens per embodiment and has no statistics for {who!r} (it has "
            f"{', '.join(encoder.embodiments or [])}): fit them once from that embodiment's videos with "
            f"`rhyme encoder whiten --encoder {encoder.run} --videos DIR --embodiment {who}`",
        )


async def receive_and_encode(
    request: Request,
    route: str,
    parse_fields: Callable[[dict[str, str]], T],
    embodiment: Callable[[T], str | None] | str | None = None,
    encoder: LoadedEncoder | None = None,
) -> tuple[T, EncodedVideo]:
    """A video route's whole intake: admission (503 when the decoders are busy) before the
    upload is read, the form, its text fields checked by ``parse_fields`` before any decoding,
    then decode + embed in a worker thread, unless the client has gone by then.

    ``embodiment``: who recorded the video, or how to read it from the parsed fields.
    ``encoder``: the one the route resolved for this request (default: the loaded one).
    """
    state: ServiceState = request.app.state.rhyme
    encoder = encoder or require_encoder(state)
    async with state.decodes.slot():
        upload = await read_video_form(request, route)
        received = time.perf_counter()
        fields = parse_fields(upload.fields)
        who = embodiment(fields) if callable(embodiment) else embodiment
        check_embodiment(encoder, who)
        async with state.decodes.turn():
            await raise_if_disconnected(request)
            encoded = await run_in_threadpool(encode_upload, state, encoder, upload, who)
    encoded.received_at = received
    return fields, encoded
