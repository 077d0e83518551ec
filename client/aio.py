"""``AsyncRhymeClient``: the asyncio SDK (httpx.AsyncClient); same methods as ``RhymeClient``."""

from __future__ import annotations

import asyncio
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

import httpx
import numpy as np

from client import _calls
from client._core import (
    Call,
    EmbeddingsInput,
    Retry,
    VideoInput,
    connection_error,
    raise_for_status,
    should_retry,
)
from client.sync import DEFAULT_URL
from client.types import ActResult, Clip, Health, ImagineResult, SessionInfo, StepResult

T = TypeVar("T")


class AsyncRhymeClient:
    """Async twin of ``RhymeClient`` (``async with AsyncRhymeClient(url) as c: await c.health()``)."""

    def __init__(
        self,
        base_url: str = DEFAULT_URL,
        token: str | None = None,
        timeout: float = 120.0,
        retry: Retry | None = None,
        transport: httpx.AsyncBaseTransport | None = None,
    ) -> None:
        self.base_url = base_url.rstrip("/")
        self.retry = retry or Retry()
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.AsyncClient(
            base_url=self.base_url, timeout=timeout, headers=headers, transport=transport
        )

    async def __aenter__(self) -> AsyncRhymeClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        await self._http.aclose()

    async def _run(self, call: Call[T]) -> T:
        for attempt in range(self.retry.attempts):
            last = attempt == self.retry.attempts - 1
            try:
                response = await self._http.request(call.method, call.path, **call.request_kwargs())
            except httpx.TransportError as exc:
                if last or not should_retry(call, exc, None):
                    raise connection_error(call, self.base_url, exc, attempt + 1) from exc
                await asyncio.sleep(self.retry.delay(attempt))
                continue
            if not last and should_retry(call, None, response):
                await asyncio.sleep(self.retry.delay(attempt, response))
                continue
            return call.parse(raise_for_status(response))
        raise AssertionError("unreachable")

    async def health(self) -> Health:
        return await self._run(_calls.health())

    async def add_clip(
        self,
        embeddings: EmbeddingsInput | None = None,
        *,
        video: VideoInput | None = None,
        id: str | None = None,
        task: str | None = None,
        demonstrator: str | None = None,
        meta: Mapping[str, Any] | None = None,
        embodiment: str | None = None,
    ) -> str:
        demonstrator = _calls.demonstrator_argument(demonstrator, embodiment)  # embodiment: deprecated
        return await self._run(_calls.add_clip(embeddings, video, id, task, demonstrator, meta))

    async def add_clips(
        self, clips: Iterable[Mapping[str, Any] | EmbeddingsInput], batch: int = 1000
    ) -> list[str]:
        ids: list[str] = []
        for group in _calls.clip_batches(clips, batch):
            ids += await self._run(_calls.add_clips(group))
        return ids

    async def get_clip(self, clip_id: str, embeddings: bool = True) -> Clip:
        return await self._run(_calls.get_clip(clip_id, embeddings))

    async def delete_clip(self, clip_id: str) -> bool:
        return await self._run(_calls.delete_clip(clip_id))

    async def imagine(
        self,
        embeddings: EmbeddingsInput | None = None,
        *,
        video: VideoInput | None = None,
        segments: int = 4,
        frames_per_segment: int = 30,
        metric: str = "ot",
        exact: bool = True,
        include_embeddings: bool = False,
        reg: float | None = None,
        candidates: int | None = None,
    ) -> ImagineResult:
        return await self._run(
            _calls.imagine(
                embeddings,
                video,
                segments,
                frames_per_segment,
                metric,
                exact,
                include_embeddings,
                reg,
                candidates,
            )
        )

    async def act(
        self,
        video: VideoInput,
        *,
        seed: int = 0,
        max_steps: int | None = None,
        return_video: bool = False,
        video_size: int | None = None,
        save_video: str | Path | None = None,
    ) -> ActResult:
        result = await self._run(
            _calls.act(video, seed, max_steps, return_video or save_video is not None, video_size)
        )
        if save_video is not None and result.video_url:
            Path(save_video).write_bytes(await self.download(result.video_url))
        return result

    async def download(self, url: str) -> bytes:
        return await self._run(_calls.download(url))

    async def create_session(self, video: VideoInput) -> SessionInfo:
        return await self._run(_calls.create_session(video))

    async def step(self, session_id: str, observation: Sequence[float] | np.ndarray) -> StepResult:
        return await self._run(_calls.step_session(session_id, observation))

    async def delete_session(self, session_id: str) -> None:
        await self._run(_calls.delete_session(session_id))
