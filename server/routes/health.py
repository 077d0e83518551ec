"""``GET /healthz`` and ``GET /metrics``."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import PlainTextResponse

from server.models import EncoderInfo, Health, PolicyInfo
from server.state import get_state

router = APIRouter(tags=["service"])


@router.get("/healthz", response_model=Health)
def healthz(request: Request) -> Health:
    """Liveness plus what is loaded: the encoder and policy runs, their steps, demonstrator and mode."""
    state = get_state(request)
    manifest = state.models.manifest if state.models is not None else None
    return Health(
        status="ok",
        clips=len(state.store),
        dim=state.store.dim,
        encoder=None if state.encoder is None else EncoderInfo(**state.encoder.describe()),
        policy=None
        if state.policy is None
        else PolicyInfo(**state.policy.describe(), manifest=None if manifest is None else str(manifest)),
    )


@router.get("/metrics", response_class=PlainTextResponse)
def metrics(request: Request) -> PlainTextResponse:
    """Prometheus text exposition."""
    text = get_state(request).metrics.registry.render()
    return PlainTextResponse(text, media_type="text/plain; version=0.0.4; charset=utf-8")
