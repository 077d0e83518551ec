"""``/clips``: insert (one or a batch), read and delete play clips."""

from __future__ import annotations

import time

from fastapi import APIRouter, Depends, Query, Request
from starlette.concurrency import run_in_threadpool

from retrieval.store import NewClip
from server.auth import require_token
from server.errors import InvalidInput
from server.routes._body import body_and_video_doc, body_doc, parse_body, validate_fields
from server.schemas import (
    BODY_ERRORS,
    GUARDED_ERRORS,
    RESERVED_CLIP_IDS,
    ClipBatchIn,
    ClipBatchOut,
    ClipCreated,
    ClipDeleted,
    ClipFromVideo,
    ClipIn,
    ClipOut,
    ClipVideoFields,
    error_responses,
)
from server.state import get_state
from server.uploads import is_multipart, receive_and_encode

router = APIRouter(tags=["clips"])


def _checked_id(clip_id: str | None) -> str | None:
    if clip_id in RESERVED_CLIP_IDS:  # /clips/batch is a route of its own (OpenAPI matches it first)
        raise InvalidInput(f"clip id {clip_id!r} is reserved (POST /clips/{clip_id} is another route)")
    return clip_id


def _new_clip(body: ClipIn) -> NewClip:
    return NewClip(body.embeddings, _checked_id(body.id), body.task, body.demonstrator, body.meta or {})


@router.post(
    "/clips",
    status_code=201,
    response_model=ClipFromVideo | ClipCreated,
    dependencies=[Depends(require_token)],
    responses=error_responses(*BODY_ERRORS, *GUARDED_ERRORS, 409, 503, 507),
    openapi_extra=body_and_video_doc(ClipIn, ClipVideoFields),
)
async def add_clip(request: Request) -> ClipFromVideo | ClipCreated:
    """Store one clip. Returns once the row is durable (fsynced). 409 if the id exists.

    JSON: the clip's embeddings. Multipart (needs a loaded encoder): a ``video`` file
    (MP4, WebM, GIF or .npz of frames) embedded with phi, plus the optional text fields
    ``id``, ``task``, ``demonstrator`` (``embodiment``: its deprecated name) and ``meta`` (a JSON object).
    """
    state = get_state(request)
    if not is_multipart(request):
        body = await parse_body(request, ClipIn)
        clip_id = (await run_in_threadpool(state.store.add_many, [_new_clip(body)]))[0]
        state.metrics.clips_written.inc()
        return ClipCreated(id=clip_id)
    fields, encoded = await receive_and_encode(
        request,
        "POST /clips",
        lambda f: validate_fields(ClipVideoFields, f),
        embodiment=lambda f: f.demonstrator,
    )
    clip = NewClip(
        encoded.embeddings, _checked_id(fields.id), fields.task, fields.demonstrator, fields.meta or {}
    )
    t0 = time.perf_counter()
    clip_id = (await run_in_threadpool(state.store.add_many, [clip]))[0]
    state.metrics.clips_written.inc()
    if encoded.thumbnail is not None:  # after the row is durable: a strip that fails costs only itself
        await run_in_threadpool(state.thumbnails.save_strip, clip_id, encoded.thumbnail)
    return ClipFromVideo(
        id=clip_id,
        n_frames=encoded.frames,
        dim=int(encoded.embeddings.shape[1]),
        timings_ms={
            "decode": encoded.decode_ms,
            "encode": encoded.encode_ms,
            "store": (time.perf_counter() - t0) * 1e3,
        },
    )


@router.post(
    "/clips/batch",
    status_code=201,
    response_model=ClipBatchOut,
    dependencies=[Depends(require_token)],
    responses=error_responses(*BODY_ERRORS, *GUARDED_ERRORS, 409, 507),
    openapi_extra=body_doc(ClipBatchIn),
)
async def add_clips(request: Request) -> ClipBatchOut:
    """Store several clips in one transaction (all or none); ids come back in request order."""
    body = await parse_body(request, ClipBatchIn)
    state = get_state(request)
    limit = state.settings.max_batch_clips
    if len(body.clips) > limit:
        raise InvalidInput(f"a batch holds at most {limit} clips, got {len(body.clips)}")
    ids = await run_in_threadpool(state.store.add_many, [_new_clip(c) for c in body.clips])
    state.metrics.clips_written.inc(len(ids))
    return ClipBatchOut(ids=ids)


@router.get("/clips/{clip_id}", response_model=ClipOut, responses=error_responses(404, 422))
def get_clip(
    clip_id: str,
    request: Request,
    embeddings: bool = Query(True, description="Include the stored embeddings."),
) -> ClipOut:
    record = get_state(request).store.get(clip_id, with_embeddings=embeddings)
    return ClipOut(
        id=record.clip_id,
        task=record.task,
        demonstrator=record.demonstrator,
        meta=record.meta,
        n_frames=record.n_frames,
        dim=record.dim,
        created_at=record.created_at,
        embeddings=record.embeddings.tolist() if record.embeddings is not None else None,
    )


@router.delete(
    "/clips/{clip_id}",
    response_model=ClipDeleted,
    dependencies=[Depends(require_token)],
    responses=error_responses(*GUARDED_ERRORS, 403, 404, 422, 507),
)
def delete_clip(clip_id: str, request: Request) -> ClipDeleted:
    state = get_state(request)
    state.store.delete(clip_id)
    state.thumbnails.remove(clip_id)
    state.metrics.clips_deleted.inc()
    return ClipDeleted(id=clip_id)
