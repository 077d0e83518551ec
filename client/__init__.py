"""Typed Python SDK for the RHyME service (httpx), sync and async, plus the ``rhyme-client`` command.

>>> from client import RhymeClient
>>> with RhymeClient("http://127.0.0.1:8000") as c:
...     result = c.act("prompt.mp4", seed=0)   # result.actions: float32 [N, 9]
"""

from client._core import Retry
from client.aio import AsyncRhymeClient
from client.errors import RhymeAPIError, RhymeConnectionError, RhymeError
from client.sync import RhymeClient, Session
from client.types import ActResult, Clip, Health, ImagineResult, Segment, SessionInfo, StepResult

__all__ = [
    "ActResult",
    "AsyncRhymeClient",
    "Clip",
    "Health",
    "ImagineResult",
    "Retry",
    "RhymeAPIError",
    "RhymeClient",
    "RhymeConnectionError",
    "RhymeError",
    "Segment",
    "Session",
    "SessionInfo",
    "StepResult",
]
