"""Every caller mistake becomes a 4xx whose ``detail`` says what was wrong."""

from __future__ import annotations

import logging
import re

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect

from retrieval.errors import (
    DuplicateClip,
    EmptyStore,
    InvalidEmbeddings,
    InvalidRequest,
    ReadOnlyStore,
    RetrievalError,
    UnknownClip,
    WorkLimitExceeded,
)
from retrieval.faults import StoreFull
from rhyme_data.video_decode import VideoError
from server.limits import ClientGone
from server.state import get_state

log = logging.getLogger("rhyme.server")


class InvalidInput(StarletteHTTPException):
    """The service's own 422: a request the schema admits but this server cannot take
    (a reserved id, a batch or step count over a limit, a prompt the loaded policy rejects).
    Errors of the retrieval layer keep their own types (``_STATUS`` maps them)."""

    def __init__(self, detail: str) -> None:
        super().__init__(status_code=422, detail=detail)


CLIENT_CLOSED = 499  # nginx's "client closed request": nobody reads it, the metrics count it

_STATUS: list[tuple[type[RetrievalError], int]] = [
    (UnknownClip, 404),
    (DuplicateClip, 409),
    (EmptyStore, 409),
    (ReadOnlyStore, 403),
    (InvalidEmbeddings, 422),
    (InvalidRequest, 422),
    (WorkLimitExceeded, 413),
    (StoreFull, 507),  # RFC 4918: the server cannot store what the request needs
]
MAX_LISTED_ERRORS = 20


def status_for(exc: RetrievalError) -> int:
    for kind, status in _STATUS:
        if isinstance(exc, kind):
            return status
    return 400


def install(app: FastAPI) -> None:
    @app.exception_handler(RetrievalError)
    async def _retrieval_error(request: Request, exc: RetrievalError) -> JSONResponse:
        if isinstance(exc, StoreFull):
            log.warning("write refused: %s", exc)
            get_state(request).metrics.store_full.inc()
        return JSONResponse(status_code=status_for(exc), content={"detail": str(exc)})

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        headers = dict(exc.headers or {})
        if exc.status_code == 405:  # say which methods the path does take (RFC 9110 15.5.6)
            headers["Allow"] = ", ".join(allowed_methods(request))
        return JSONResponse(status_code=exc.status_code, content={"detail": exc.detail}, headers=headers)

    @app.exception_handler(ClientDisconnect)
    @app.exception_handler(ClientGone)
    async def _client_gone(request: Request, exc: Exception) -> JSONResponse:
        if isinstance(exc, ClientGone):
            log.info("client went away: %s", exc)
            get_state(request).metrics.stopped.labels(route=exc.route, when=exc.when).inc()
        else:  # the body was still arriving
            log.info("client went away: %s %s (while sending its request)", request.method, request.url.path)
        return JSONResponse(status_code=CLIENT_CLOSED, content={"detail": "the client closed the request"})

    @app.exception_handler(VideoError)
    async def _video_error(_: Request, exc: VideoError) -> JSONResponse:
        return JSONResponse(status_code=exc.status, content={"detail": str(exc)})

    @app.exception_handler(RequestValidationError)
    async def _validation_error(_: Request, exc: RequestValidationError) -> JSONResponse:
        # FastAPI's default echoes the offending input, which can be megabytes of floats.
        errors = exc.errors()
        listed = [
            {"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", "")}
            for e in errors[:MAX_LISTED_ERRORS]
        ]
        if len(errors) > MAX_LISTED_ERRORS:
            listed.append(
                {"loc": [], "msg": f"... and {len(errors) - MAX_LISTED_ERRORS} more errors", "type": "more"}
            )
        return JSONResponse(status_code=422, content={"detail": listed})


def allowed_methods(request: Request) -> list[str]:
    """Every method the OpenAPI document lists for a path template this request's path fits."""
    path = request.url.path
    paths = request.app.openapi().get("paths", {})
    if path in paths:  # OpenAPI: a concrete path is matched before the templated ones
        matched = [paths[path]]
    else:
        matched = [
            ops
            for template, ops in paths.items()
            if re.fullmatch(re.sub(r"\\\{[^/]+?\\\}", "[^/]+", re.escape(template)), path)
        ]
    return sorted({m.upper() for ops in matched for m in ops if m.lower() in HTTP_METHODS})


HTTP_METHODS = {"get", "put", "post", "delete", "options", "head", "patch", "trace"}
