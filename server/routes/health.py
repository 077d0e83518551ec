"""``GET /healthz`` and ``GET /metrics``."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.responses import PlainTextResponse

from server.auth import is_authorized
from server.metrics import CONTENT_TYPE
from server.schemas import EncoderInfo, Health, PolicyInfo, StoreHealth
from server.state import get_state

router = APIRouter(tags=["service"])


@router.get("/healthz", response_model=Health)
def healthz(request: Request) -> Health:
    """Liveness plus what is loaded: the encoder and policy runs, their steps, demonstrator and mode.

    With a token configured, a caller without it sees the runs' folder names, not their paths.
    """
    state = get_state(request)
    shown = _full_path if is_authorized(request) else _name_only
    manifest = state.models.manifest
    encoder = None
    if state.encoder is not None:
        info = state.encoder.describe()
        encoder = EncoderInfo(**{**info, "path": shown(info["path"])})
    policy = None
    if state.policy is not None:
        info = state.policy.describe()
        info.update(path=shown(info["path"]), trained_with_encoder=shown(info.get("trained_with_encoder")))
        policy = PolicyInfo(**info, manifest=shown(None if manifest is None else str(manifest)))
    store = StoreHealth(**state.store.disk.report())
    status = "ok" if store.writable else "read-only: the store's disk is full"
    return Health(
        status=status,
        clips=len(state.store),
        dim=state.store.dim,
        encoder=encoder,
        policy=policy,
        store=store,
    )


def _full_path(path: str | None) -> str | None:
    return path


def _name_only(path: str | None) -> str | None:
    return None if path is None else Path(path).name


@router.get("/metrics", response_class=PlainTextResponse)
def metrics(request: Request) -> PlainTextResponse:
    """Prometheus text exposition."""
    return PlainTextResponse(get_state(request).metrics.render(), media_type=CONTENT_TYPE)
