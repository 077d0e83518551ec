"""Cost limits: the request body's size and time (pure ASGI: 413 from Content-Length or while
streaming the body, 408 when it is not complete in time), admission of costly work (503 +
Retry-After when full) and stopping work whose client has gone."""

from __future__ import annotations

import asyncio
import json
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import HTTPException, Request
from starlette.types import ASGIApp, Message, Receive, Scope, Send


class BodyRefused(HTTPException):
    """An HTTPException, so FastAPI's body reader re-raises it as is (it wraps anything else as 400)."""


class BodyTooLarge(BodyRefused):
    def __init__(self, limit: int) -> None:
        super().__init__(status_code=413, detail=f"request body exceeds the limit of {limit} bytes")


class BodyTimeout(BodyRefused):
    def __init__(self, seconds: float) -> None:
        super().__init__(
            status_code=408, detail=f"request body not complete within {seconds:g} s of the first read"
        )


class BodyLimitMiddleware:
    """413 beyond ``max_body_bytes``; 408 when the body takes longer than ``body_timeout_s``
    from the app's first read to its last chunk (a slow trickle holds a connection and, for
    uploads, a place in the decode queue). 0 disables the deadline."""

    def __init__(self, app: ASGIApp, max_body_bytes: int, body_timeout_s: float = 0.0) -> None:
        self.app = app
        self.max_body_bytes = int(max_body_bytes)
        self.body_timeout_s = float(body_timeout_s)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.max_body_bytes
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                if not value.isdigit():
                    await _reply(send, 400, "invalid Content-Length header")
                    return
                if int(value) > limit:
                    await _reply(send, 413, BodyTooLarge(limit).detail)
                    return
        received = 0
        started = False
        body_done = False
        deadline: float | None = None
        loop = asyncio.get_running_loop()

        async def limited_receive() -> Message:
            nonlocal received, body_done, deadline
            if body_done or self.body_timeout_s <= 0:
                message = await receive()
            else:
                if deadline is None:
                    deadline = loop.time() + self.body_timeout_s
                try:
                    message = await asyncio.wait_for(receive(), max(0.0, deadline - loop.time()))
                except TimeoutError:
                    raise BodyTimeout(self.body_timeout_s) from None
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:  # chunked uploads, or a body longer than announced
                    raise BodyTooLarge(limit)
                body_done = body_done or not message.get("more_body", False)
            else:
                body_done = True
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except BodyRefused as exc:
            if started:
                raise
            await _reply(send, exc.status_code, exc.detail)


async def _reply(send: Send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())],
        }
    )
    await send({"type": "http.response.body", "body": body})


class Admission:
    """At most ``running`` jobs of one kind at once and ``queued`` waiting; beyond, 503 + Retry-After.

    Two steps: ``slot()`` admits a request (or refuses it) before its upload is read, so a
    full service costs a refused caller one small request; ``turn()``, inside it, waits for
    one of the ``running`` places for the costly part only, so a slow upload holds a place
    in the queue, not a worker. Used on the event loop only.
    """

    def __init__(self, what: str, running: int, queued: int, retry_after_s: int = 1) -> None:
        self.what = what
        self.running, self.queued = max(1, int(running)), max(0, int(queued))
        self.retry_after_s = int(retry_after_s)
        self.inflight = 0
        self._slots = asyncio.Semaphore(self.running)

    @asynccontextmanager
    async def slot(self) -> AsyncIterator[None]:
        if self.inflight >= self.running + self.queued:
            raise HTTPException(
                status_code=503,
                detail=f"busy: {self.inflight} {self.what} running or queued (the limit is "
                f"{self.running} + {self.queued} queued); retry shortly",
                headers={"Retry-After": str(self.retry_after_s)},
            )
        self.inflight += 1
        try:
            yield
        finally:
            self.inflight -= 1

    @asynccontextmanager
    async def turn(self) -> AsyncIterator[None]:
        async with self._slots:
            yield


class ClientGone(Exception):
    """The caller disconnected: its queued work is skipped (``when="queued"``), its running
    work stopped (``when="running"``)."""

    def __init__(self, request: Request, when: str) -> None:
        self.route, self.when = request.url.path, when
        action = "skipped while queued" if when == "queued" else "stopped part way"
        super().__init__(f"{request.method} {request.url.path}: {action}")


async def raise_if_disconnected(request: Request) -> None:
    """Call only once the body has been read (Starlette's check consumes a message)."""
    if await request.is_disconnected():
        raise ClientGone(request, "queued")


@asynccontextmanager
async def stop_on_disconnect(request: Request) -> AsyncIterator[threading.Event]:
    """An event set as soon as the client disconnects, for work running in a thread to poll.

    Use once the body has been read: a watcher task then waits for the ASGI
    ``http.disconnect`` message, which the server sends when the connection drops.
    """
    gone = threading.Event()

    async def watch() -> None:
        while (await request.receive())["type"] != "http.disconnect":
            pass
        gone.set()

    watcher = asyncio.create_task(watch())
    try:
        yield gone
    finally:
        watcher.cancel()
