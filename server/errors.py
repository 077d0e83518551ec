"""Every caller mistake becomes a 4xx whose ``detail`` says what was wrong."""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.requests import ClientDisconnect

from retrieval.errors import (
    DuplicateClip,
    EmptyStore,
    InvalidEmbeddings,
    InvalidRequest,
    ReadOnlyStore,
    RetrievalError,
    UnknownClip,
)
from server.limits import ClientGone
from server.video import VideoError

log = logging.getLogger("rhyme.server")
CLIENT_CLOSED = 499  # nginx's "client closed request": nobody reads it, the metrics count it

_STATUS: list[tuple[type[RetrievalError], int]] = [
    (UnknownClip, 404),
    (DuplicateClip, 409),
    (EmptyStore, 409),
    (ReadOnlyStore, 403),
    (InvalidEmbeddings, 422),
    (InvalidRequest, 422),
]
MAX_LISTED_ERRORS = 20


def status_for(exc: RetrievalError) -> int:
    for kind, status in _STATUS:
        if isinstance(exc, kind):
            return status
    return 400


def install(app: FastAPI) -> None:
    @app.exception_handler(RetrievalError)
    async def _retrieval_error(_: Request, exc: RetrievalError) -> JSONResponse:
        return JSONResponse(status_code=status_for(exc), content={"detail": str(exc)})

    @app.exception_handler(ClientDisconnect)
    @app.exception_handler(ClientGone)
    async def _client_gone(request: Request, exc: Exception) -> JSONResponse:
        log.info("client went away: %s %s (work skipped)", request.method, request.url.path)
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
