"""What the sync and async clients share: request descriptions, retries, error decoding.

Every API method is written once as a ``Call`` (method, path, body, how to read the
answer); ``RhymeClient`` and ``AsyncRhymeClient`` only differ in how they send it.
"""

from __future__ import annotations

import io
import random
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar

import httpx
import numpy as np

from client.errors import RhymeAPIError, RhymeConnectionError

T = TypeVar("T")
VideoInput = str | Path | bytes | np.ndarray  # a file, its bytes, or uint8 frames [T, H, W, 3]
EmbeddingsInput = Sequence[Sequence[float]] | np.ndarray

# Transport errors that mean the request never reached the server: safe to resend any call.
NOT_SENT = (httpx.ConnectError, httpx.ConnectTimeout, httpx.PoolTimeout)
RETRY_STATUS = frozenset({503})


@dataclass(frozen=True)
class Retry:
    """Exponential backoff with jitter: ``base * 2**attempt`` capped at ``cap`` seconds.

    A server's ``Retry-After`` wins (capped). Not a retry library (tenacity, backoff): the
    policy is these few lines, shared by the sync and the async client through this sans-IO
    core, where a library would need one decorator per I/O style and a custom wait for
    ``Retry-After``.
    """

    attempts: int = 4  # tries in all (1 = no retry)
    base: float = 0.25
    cap: float = 4.0

    def delay(self, attempt: int, response: httpx.Response | None = None) -> float:
        if response is not None:
            after = response.headers.get("retry-after", "")
            if after.replace(".", "", 1).isdigit():
                return min(float(after), self.cap)
        return min(self.cap, self.base * 2**attempt) * (0.5 + random.random() / 2)


@dataclass
class Call(Generic[T]):
    method: str
    path: str
    parse: Callable[[httpx.Response], T]
    json: Any = None
    params: Mapping[str, Any] | None = None
    files: dict[str, tuple[str, bytes, str]] | None = None
    data: dict[str, str] | None = None
    idempotent: bool = False  # safe to resend after a transport error mid-request
    headers: dict[str, str] = field(default_factory=dict)

    def request_kwargs(self) -> dict[str, Any]:
        kw: dict[str, Any] = {"params": self.params, "headers": self.headers or None}
        if self.files is not None:
            kw["files"] = self.files
            kw["data"] = self.data or {}
        elif self.json is not None:
            kw["json"] = self.json
        return kw


def should_retry(call: Call[Any], exc: Exception | None, response: httpx.Response | None) -> bool:
    if response is not None:
        return response.status_code in RETRY_STATUS
    if isinstance(exc, NOT_SENT):
        return True
    return call.idempotent and isinstance(exc, httpx.TransportError)


def raise_for_status(response: httpx.Response) -> httpx.Response:
    if response.status_code < 400:
        return response
    try:
        detail = response.json().get("detail", response.text)
    except ValueError:
        detail = response.text
    raise RhymeAPIError(response.status_code, detail, response.request.method, str(response.request.url))


def connection_error(call: Call[Any], base_url: str, exc: Exception, attempts: int) -> RhymeConnectionError:
    return RhymeConnectionError(
        f"{call.method} {base_url}{call.path} failed after {attempts} attempt(s): {exc}"
    )


# -- request bodies ----------------------------------------------------------------------


def video_part(video: VideoInput) -> tuple[str, bytes, str]:
    """A multipart file tuple; the server recognises the format from the bytes themselves."""
    if isinstance(video, np.ndarray):
        frames = np.asarray(video)
        if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
            raise ValueError(f"frames must be uint8 [T, H, W, 3], got {frames.dtype} {list(frames.shape)}")
        buf = io.BytesIO()
        np.savez(buf, frames=frames)
        return "frames.npz", buf.getvalue(), "application/octet-stream"
    if isinstance(video, bytes | bytearray):
        return "video", bytes(video), "application/octet-stream"
    path = Path(video)
    mime = {".mp4": "video/mp4", ".webm": "video/webm", ".gif": "image/gif"}.get(
        path.suffix.lower(), "application/octet-stream"
    )
    return path.name, path.read_bytes(), mime


def embeddings_json(embeddings: EmbeddingsInput) -> list[list[float]]:
    arr = np.asarray(embeddings, dtype=np.float64)
    if arr.ndim != 2:
        raise ValueError(f"embeddings must be [frames, dim], got shape {list(arr.shape)}")
    return arr.tolist()


def form_fields(**values: Any) -> dict[str, str]:
    """Multipart text fields; None is left out, booleans as 'true'/'false', dicts as JSON."""
    import json

    out: dict[str, str] = {}
    for key, value in values.items():
        if value is None:
            continue
        if isinstance(value, bool):
            out[key] = "true" if value else "false"
        elif isinstance(value, dict):
            out[key] = json.dumps(value)
        else:
            out[key] = str(value)
    return out


def json_of(response: httpx.Response) -> Any:
    return response.json()
