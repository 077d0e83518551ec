"""``POST /imagine``: Imagine-Demo over the store (the same ``imagine_demo`` the trainer calls)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from fastapi import APIRouter, Depends, HTTPException, Request
from starlette.concurrency import run_in_threadpool

from retrieval.cancel import Cancelled, SearchGuard, guarded
from retrieval.imagine import imagine_demo
from server.auth import require_token
from server.limits import ClientGone, raise_if_disconnected, stop_on_disconnect
from server.routes._body import body_and_video_doc, parse_body, validate_fields
from server.schemas import BODY_ERRORS, GUARDED_ERRORS, ImagineIn, ImagineOptions, ImagineOut, error_responses
from server.settings import Settings
from server.state import ServiceState, get_state
from server.uploads import is_multipart, receive_and_encode

router = APIRouter(tags=["imagine"])


@router.post(
    "/imagine",
    response_model=ImagineOut,
    dependencies=[Depends(require_token)],
    responses=error_responses(*BODY_ERRORS, *GUARDED_ERRORS, 409, 503),
    openapi_extra=body_and_video_doc(ImagineIn, ImagineOptions),
)
async def imagine(request: Request) -> ImagineOut:
    """Retrieve the best play clip for each chunk of the robot embedding sequence.

    Needs the token when one is set (a search can cost seconds). ``distance`` is the OT transport cost ``<P, C>`` at
    ``reg`` (or the TCC distance); ``certified`` says the answer equals the exhaustive one.
    Multipart (needs a loaded encoder): a ``video`` file embedded with phi, the options as
    form fields; ``timings_ms`` then also has ``decode`` and ``encode``.
    """
    state = get_state(request)
    if not is_multipart(request):
        body = await parse_body(request, ImagineIn)
        _check_cost(state.settings, len(body.embeddings), body, len(state.store), state.store.frames_per_clip)
        return await _search(request, state, body.embeddings, body)

    def options_of(fields: dict[str, str]) -> ImagineOptions:
        options = validate_fields(ImagineOptions, fields)
        _check_cost(state.settings, None, options, len(state.store), state.store.frames_per_clip)
        return options

    # The query is the robot's own video.
    options, encoded = await receive_and_encode(request, "POST /imagine", options_of, embodiment="robot")
    out = await _search(request, state, encoded.embeddings, options)
    out.timings_ms.update(decode=encoded.decode_ms, encode=encoded.encode_ms)
    return out


def _check_cost(
    settings: Settings, frames: int | None, options: ImagineOptions, clips: int, frames_per_clip: int
) -> None:
    """413 for a query beyond the limits that bound one search's CPU time and memory."""
    if frames is not None and frames > settings.max_query_frames:
        raise HTTPException(
            status_code=413,
            detail=f"the query has {frames} frames; the limit is {settings.max_query_frames}",
        )
    points = options.segments * options.frames_per_segment
    if points > settings.max_query_points:
        raise HTTPException(
            status_code=413,
            detail=f"segments x frames_per_segment is {options.segments} x {options.frames_per_segment} "
            f"= {points}; the limit is {settings.max_query_points}",
        )
    if options.metric == "tcc":
        # TCC has no certified pruning and costs ~frames^2 per clip pair: bound the product.
        scored = clips if options.exact else min(clips, options.candidates or settings.approx_candidates)
        work = points * max(options.frames_per_segment, frames_per_clip) * scored
        if work > settings.max_tcc_work:
            raise HTTPException(
                status_code=413,
                detail=f"this TCC query would score {scored} clips at {options.segments} x "
                f"{options.frames_per_segment} frames ({work} units; the limit is {settings.max_tcc_work}): "
                "use fewer frames per segment, exact=false, or metric 'ot'",
            )


async def _search(
    request: Request, state: ServiceState, embeddings: Any, options: ImagineOptions
) -> ImagineOut:
    async with state.searches.slot(), state.searches.turn():
        await raise_if_disconnected(request)  # queued behind others, and the caller has gone
        async with stop_on_disconnect(request) as gone:
            try:
                return await run_in_threadpool(_answer, state, embeddings, options, gone.is_set)
            except Cancelled:  # the caller left mid-search: the rest of it was not run
                raise ClientGone(request, "running") from None


def _answer(
    state: ServiceState, embeddings: Any, body: ImagineOptions, stop: Callable[[], bool]
) -> ImagineOut:
    overrides = {"reg": body.reg, "approx_candidates": body.candidates}
    frames = len(embeddings)  # a short query: one chunk per frame, not a refusal
    with guarded(SearchGuard(stop=stop, max_ot_work=state.settings.max_ot_work)):
        result = imagine_demo(
            state.store,
            embeddings,
            segments=min(body.segments, frames) if frames else body.segments,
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
    m.segments.labels(metric=body.metric, mode=mode).inc(len(result.segments))
    m.scored.labels(metric=body.metric, mode=mode).inc(result.candidates_scored)
    m.search_time.labels(metric=body.metric, mode=mode).observe(result.timings_ms["search"] / 1e3)
    if result.unconverged_pairs:
        m.unconverged.inc(result.unconverged_pairs)
    return ImagineOut(**result.to_dict(include_embeddings=body.include_embeddings))
