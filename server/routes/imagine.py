"""``POST /imagine``: Imagine-Demo over the store (the same ``imagine_demo`` the trainer calls)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from starlette.concurrency import run_in_threadpool

from retrieval.imagine import imagine_demo
from server.models import ImagineIn, ImagineOut
from server.routes._body import body_doc, parse_body
from server.state import get_state

router = APIRouter(tags=["imagine"])


@router.post("/imagine", response_model=ImagineOut, openapi_extra=body_doc(ImagineIn))
async def imagine(request: Request) -> ImagineOut:
    """Retrieve the best play clip for each chunk of the robot embedding sequence.

    No token needed (reads only). ``distance`` is the OT transport cost ``<P, C>`` at
    ``reg`` (or the TCC distance); ``certified`` says the answer equals the exhaustive one.
    """
    body = await parse_body(request, ImagineIn)
    return await run_in_threadpool(_answer, body, request)


def _answer(body: ImagineIn, request: Request) -> ImagineOut:
    state = get_state(request)
    overrides = {"reg": body.reg, "approx_candidates": body.candidates}
    result = imagine_demo(
        state.store,
        body.embeddings,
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
