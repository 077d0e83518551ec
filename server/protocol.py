"""A header timeout for uvicorn's HTTP/1.1 protocol (uvicorn has none of its own).

uvicorn starts a request's ASGI task only once its headers are complete, and until then
nothing bounds how long a connection may take to send them: a client that opens
connections and trickles header bytes (slowloris) holds them for ever. This protocol
arms a timer whenever the connection is waiting for a request's headers (when it opens,
and when the next request on a kept-alive connection starts) and answers 408 and closes
the connection if they are not complete in time. The body has its own deadline, in the
ASGI layer (``server.limits.BodyLimitMiddleware``).

It subclasses uvicorn's ``AutoHTTPProtocol`` (httptools when installed, else h11), so the
parser stays the one uvicorn would pick; both create ``self.cycle`` when a request's
headers are complete, which is the state read here.
"""

from __future__ import annotations

import asyncio
import logging

from uvicorn.protocols.http.auto import AutoHTTPProtocol

log = logging.getLogger("rhyme.server")

_TIMEOUT_BODY = b'{"detail": "request headers not complete within the header timeout"}'
_TIMEOUT_RESPONSE = (
    b"HTTP/1.1 408 Request Timeout\r\ncontent-type: application/json\r\nconnection: close\r\n"
    + b"content-length: %d\r\n\r\n" % len(_TIMEOUT_BODY)
    + _TIMEOUT_BODY
)


class HeaderTimeoutProtocol(AutoHTTPProtocol):  # type: ignore[misc, valid-type]
    header_timeout_s: float = 10.0

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        self._header_timer: asyncio.TimerHandle | None = None
        super().connection_made(transport)
        self._arm_header_timer()

    def data_received(self, data: bytes) -> None:
        if self._header_timer is None and self._awaiting_headers():
            self._arm_header_timer()  # the next request on a kept-alive connection begins
        super().data_received(data)
        if not self._awaiting_headers():
            self._cancel_header_timer()

    def connection_lost(self, exc: Exception | None) -> None:
        self._cancel_header_timer()
        super().connection_lost(exc)

    def _awaiting_headers(self) -> bool:
        cycle = getattr(self, "cycle", None)
        return cycle is None or cycle.response_complete

    def _arm_header_timer(self) -> None:
        if self.header_timeout_s > 0:
            self._header_timer = self.loop.call_later(self.header_timeout_s, self._on_header_timeout)

    def _cancel_header_timer(self) -> None:
        if self._header_timer is not None:
            self._header_timer.cancel()
            self._header_timer = None

    def _on_header_timeout(self) -> None:
        self._header_timer = None
        if self.transport.is_closing() or not self._awaiting_headers():
            return
        client = "{}:{}".format(*self.client) if self.client else "a client"
        log.info(
            "closed the connection of %s: no complete request headers in %.0f s",
            client,
            self.header_timeout_s,
        )
        self.transport.write(_TIMEOUT_RESPONSE)
        self.transport.close()


def with_header_timeout(seconds: float) -> type[HeaderTimeoutProtocol]:
    """A protocol class for ``uvicorn.run(http=...)`` with this header timeout (0: none)."""
    return type("HeaderTimeoutProtocol", (HeaderTimeoutProtocol,), {"header_timeout_s": float(seconds)})
