"""``POST /imagine``: Imagine-Demo over the store (the same ``imagine_demo`` the trainer calls)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from starlette.concurrency import run_in_threadpool

from retrieval.imagine import imagine_demo
from server.models import ImagineIn, ImagineOptions, ImagineOut
from server.routes._body import body_and_video_doc, parse_body, validate_fields
from server.state import ServiceState, get_state
from server.uploads import encode_upload, is_multipart, read_video_form, require_encoder

router = APIRouter(tags=["imagine"])


@router.post(
    "/imagine", response_model=ImagineOut, openapi_extra=body_and_video_doc(ImagineIn, ImagineOptions)
)
async def imagine(request: Request) -> ImagineOut:
    """Retrieve the best play clip for each chunk of the robot embedding sequence.

    No token needed (reads only). ``distance`` is the OT transport cost ``<P, C>`` at
    ``reg`` (or the TCC distance); ``certified`` says the answer equals the exhaustive one.
    Multipart (needs a loaded encoder): a ``video`` file embedded with phi, the options as
    form fields; ``timings_ms`` then also has ``decode`` and ``encode``.
    """
    state = get_state(request)
    if not is_multipart(request):
        body = await parse_body(request, ImagineIn)
        return await run_in_threadpool(_answer, state, body.embeddings, body)
    require_encoder(state)
    upload = await read_video_form(request, "POST /imagine")
    options = validate_fields(ImagineOptions, upload.fields)
    encoded = await run_in_threadpool(encode_upload, state, upload)
    out = await run_in_threadpool(_answer, state, encoded.embeddings, options)
    out.timings_ms.update(decode=encoded.decode_ms, encode=encoded.encode_ms)
    return out


def _answer(state: ServiceState, embeddings: Any, body: ImagineOptions) -> ImagineOut:
    overrides = {"reg": body.reg, "approx_candidates": body.candidates}
    result = imagine_demo(
        state.store,
        embeddings,
        segments=body.segments,
        frames_per_segment=body.frames_per_segment,
        metric=body.metric,
        exact=body.exact,
        include_embeddings=body.include_embeddings,
        config=state.search,
        recall_monitor=state.recall,
        **overrides,
    )
    mode = "exact" if body.exact else "approx"
    m = state.metrics
    m.segments.inc(len(result.segments), metric=body.metric, mode=mode)
    m.scored.inc(result.candidates_scored, metric=body.metric, mode=mode)
    m.search_time.observe(result.timings_ms["search"] / 1e3, metric=body.metric, mode=mode)
    if result.unconverged_pairs:
        m.unconverged.inc(result.unconverged_pairs)
    return ImagineOut(**result.to_dict(include_embeddings=body.include_embeddings))
