"""``RhymeClient``: the blocking SDK (httpx.Client)."""

from __future__ import annotations

import time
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
from client.types import ActResult, Clip, Health, ImagineResult, SessionInfo, StepResult

T = TypeVar("T")
DEFAULT_URL = "http://127.0.0.1:8000"


class RhymeClient:
    """Talk to a RHyME service. Errors raise ``RhymeAPIError(status, detail)``; 503s and
    connection failures are retried with exponential backoff (``retry``)."""

    def __init__(
        self,
        base_url: str = DEFAULT_URL,
        token: str | None = None,
        timeout: float = 120.0,
        retry: Retry | None = None,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        self.base_url = base_url.rstrip("/")
        self.retry = retry or Retry()
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.Client(
            base_url=self.base_url, timeout=timeout, headers=headers, transport=transport
        )

    def __enter__(self) -> RhymeClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    def _run(self, call: Call[T]) -> T:
        for attempt in range(self.retry.attempts):
            last = attempt == self.retry.attempts - 1
            try:
                response = self._http.request(call.method, call.path, **call.request_kwargs())
            except httpx.TransportError as exc:
                if last or not should_retry(call, exc, None):
                    raise connection_error(call, self.base_url, exc, attempt + 1) from exc
                time.sleep(self.retry.delay(attempt))
                continue
            if not last and should_retry(call, None, response):
                time.sleep(self.retry.delay(attempt, response))
                continue
            return call.parse(raise_for_status(response))
        raise AssertionError("unreachable")

    # -- service ---------------------------------------------------------------------------
    def health(self) -> Health:
        return self._run(_calls.health())

    # -- clips -----------------------------------------------------------------------------
    def add_clip(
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
        """Store one clip from its embeddings ``[T, D]`` or a video (embedded by the server); its id.

        ``demonstrator``: who recorded it (e.g. ``"sphere-easy"``); ``embodiment`` is its
        deprecated name (DeprecationWarning; TypeError if both are given)."""
        demonstrator = _calls.demonstrator_argument(demonstrator, embodiment)  # embodiment: deprecated
        return self._run(_calls.add_clip(embeddings, video, id, task, demonstrator, meta))

    def add_clips(self, clips: Iterable[Mapping[str, Any] | EmbeddingsInput], batch: int = 1000) -> list[str]:
        """Store many clips, ``batch`` (and at most 2M numbers) per request, each all-or-none; ids in order."""
        ids: list[str] = []
        for group in _calls.clip_batches(clips, batch):
            ids += self._run(_calls.add_clips(group))
        return ids

    def get_clip(self, clip_id: str, embeddings: bool = True) -> Clip:
        return self._run(_calls.get_clip(clip_id, embeddings))

    def delete_clip(self, clip_id: str) -> bool:
        return self._run(_calls.delete_clip(clip_id))

    # -- imagine ---------------------------------------------------------------------------
    def imagine(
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
        """Imagine-Demo for an embedding sequence or a video (path, bytes or uint8 frames)."""
        return self._run(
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

    # -- act -------------------------------------------------------------------------------
    def act(
        self,
        video: VideoInput,
        *,
        seed: int = 0,
        max_steps: int | None = None,
        return_video: bool = False,
        video_size: int | None = None,
        save_video: str | Path | None = None,
    ) -> ActResult:
        """Roll the service's policy out in the sim for this prompt video; actions ``[N, 9]``.

        ``save_video`` asks for the rollout's MP4 and writes it there.
        """
        result = self._run(
            _calls.act(video, seed, max_steps, return_video or save_video is not None, video_size)
        )
        if save_video is not None and result.video_url:
            Path(save_video).write_bytes(self.download(result.video_url))
        return result

    def download(self, url: str) -> bytes:
        """The bytes at a URL the service returned (such as ``ActResult.video_url``)."""
        return self._run(_calls.download(url))

    def create_session(self, video: VideoInput) -> SessionInfo:
        return self._run(_calls.create_session(video))

    def step(self, session_id: str, observation: Sequence[float] | np.ndarray) -> StepResult:
        """The next action chunk ``[action_horizon, 9]`` for the robot's observation (30 floats)."""
        return self._run(_calls.step_session(session_id, observation))

    def delete_session(self, session_id: str) -> None:
        self._run(_calls.delete_session(session_id))

    def session(self, video: VideoInput) -> Session:
        """A closed-loop session as a context manager (deleted on exit)."""
        return Session(self, self.create_session(video))


class Session:
    def __init__(self, client: RhymeClient, info: SessionInfo) -> None:
        self.client = client
        self.info = info
        self.id = info.session_id

    def step(self, observation: Sequence[float] | np.ndarray) -> np.ndarray:
        return self.client.step(self.id, observation).actions

    def close(self) -> None:
        self.client.delete_session(self.id)

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
