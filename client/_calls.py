"""One ``Call`` per API operation (shared by the sync and async clients)."""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import Any
from urllib.parse import quote

import numpy as np

from client._core import Call, EmbeddingsInput, VideoInput, embeddings_json, form_fields, json_of, video_part
from client.types import ActResult, Clip, Health, ImagineResult, SessionInfo, StepResult


def _seg(value: str) -> str:
    return quote(value, safe="")


def health() -> Call[Health]:
    return Call("GET", "/healthz", lambda r: Health.from_json(r.json()), idempotent=True)


def demonstrator_argument(
    demonstrator: str | None, embodiment: str | None, stacklevel: int = 3
) -> str | None:
    """(The SDK's own copy of ``retrieval.store.demonstrator_argument``: the client depends on
    httpx and numpy only, not on the retrieval engine's FAISS and POT.)

    ``demonstrator``, or the value given under its deprecated name ``embodiment`` (with a
    DeprecationWarning pointing ``stacklevel`` frames up); TypeError when both are given."""
    if embodiment is None:
        return demonstrator
    if demonstrator is not None:
        raise TypeError("give demonstrator only (embodiment is its deprecated name), not both")
    warnings.warn("embodiment is deprecated; use demonstrator", DeprecationWarning, stacklevel=stacklevel)
    return embodiment


def _clip_json(
    embeddings: EmbeddingsInput,
    clip_id: str | None,
    task: str | None,
    demonstrator: str | None,
    meta: Mapping[str, Any] | None,
) -> dict[str, Any]:
    body: dict[str, Any] = {"embeddings": embeddings_json(embeddings)}
    for key, value in (("id", clip_id), ("task", task), ("demonstrator", demonstrator), ("meta", meta)):
        if value is not None:
            body[key] = dict(value) if key == "meta" else value
    return body


def add_clip(
    embeddings: EmbeddingsInput | None = None,
    video: VideoInput | None = None,
    clip_id: str | None = None,
    task: str | None = None,
    demonstrator: str | None = None,
    meta: Mapping[str, Any] | None = None,
) -> Call[str]:
    if (embeddings is None) == (video is None):
        raise ValueError("give exactly one of embeddings or video")
    parse = lambda r: r.json()["id"]  # noqa: E731
    if video is not None:
        fields = form_fields(
            id=clip_id, task=task, demonstrator=demonstrator, meta=dict(meta) if meta else None
        )
        return Call("POST", "/clips", parse, files={"video": video_part(video)}, data=fields)
    return Call("POST", "/clips", parse, json=_clip_json(embeddings, clip_id, task, demonstrator, meta))


def add_clips(clips: Iterable[Mapping[str, Any] | EmbeddingsInput]) -> Call[list[str]]:
    """Each clip: an array ``[T, D]`` or a mapping with ``embeddings`` and optional
    id/task/demonstrator/meta (``embodiment``: deprecated name of ``demonstrator``)."""
    body = []
    for c in clips:
        if isinstance(c, Mapping):
            # stacklevel 4: the warning names the caller of RhymeClient.add_clips
            demonstrator = demonstrator_argument(c.get("demonstrator"), c.get("embodiment"), 4)
            body.append(_clip_json(c["embeddings"], c.get("id"), c.get("task"), demonstrator, c.get("meta")))
        else:
            body.append(_clip_json(c, None, None, None, None))
    return Call("POST", "/clips/batch", lambda r: list(r.json()["ids"]), json={"clips": body})


# Numbers per /clips/batch request: well under the server's default max_json_values (8M),
# which refuses a body before parsing it.
MAX_VALUES_PER_BATCH = 2_000_000


def clip_batches(
    clips: Iterable[Mapping[str, Any] | EmbeddingsInput], batch: int, max_values: int = MAX_VALUES_PER_BATCH
) -> Iterator[list[Mapping[str, Any] | EmbeddingsInput]]:
    """Consecutive groups of at most ``batch`` clips and ``max_values`` embedding numbers (a clip
    larger than that goes alone)."""
    group: list[Mapping[str, Any] | EmbeddingsInput] = []
    values = 0
    for c in clips:
        emb = c["embeddings"] if isinstance(c, Mapping) else c
        n = int(emb.size) if isinstance(emb, np.ndarray) else sum(len(row) for row in emb)
        if group and (len(group) >= batch or values + n > max_values):
            yield group
            group, values = [], 0
        group.append(c)
        values += n
    if group:
        yield group


def get_clip(clip_id: str, embeddings: bool = True) -> Call[Clip]:
    return Call(
        "GET",
        f"/clips/{_seg(clip_id)}",
        lambda r: Clip.from_json(r.json()),
        params={"embeddings": "true" if embeddings else "false"},
        idempotent=True,
    )


def delete_clip(clip_id: str) -> Call[bool]:
    return Call("DELETE", f"/clips/{_seg(clip_id)}", lambda r: bool(r.json()["deleted"]), idempotent=True)


def imagine(
    embeddings: EmbeddingsInput | None = None,
    video: VideoInput | None = None,
    segments: int = 4,
    frames_per_segment: int = 30,
    metric: str = "ot",
    exact: bool = True,
    include_embeddings: bool = False,
    reg: float | None = None,
    candidates: int | None = None,
) -> Call[ImagineResult]:
    if (embeddings is None) == (video is None):
        raise ValueError("give exactly one of embeddings or video")
    options: dict[str, Any] = {
        "segments": segments,
        "frames_per_segment": frames_per_segment,
        "metric": metric,
        "exact": exact,
        "include_embeddings": include_embeddings,
        "reg": reg,
        "candidates": candidates,
    }
    parse = lambda r: ImagineResult.from_json(r.json())  # noqa: E731
    if video is not None:
        return Call(
            "POST",
            "/imagine",
            parse,
            files={"video": video_part(video)},
            data=form_fields(**options),
            idempotent=True,
        )
    body = {k: v for k, v in options.items() if v is not None}
    return Call(
        "POST", "/imagine", parse, json={"embeddings": embeddings_json(embeddings), **body}, idempotent=True
    )


def act(
    video: VideoInput,
    seed: int = 0,
    max_steps: int | None = None,
    return_video: bool = False,
    video_size: int | None = None,
) -> Call[ActResult]:
    fields = form_fields(seed=seed, max_steps=max_steps, return_video=return_video, video_size=video_size)
    return Call(
        "POST",
        "/act",
        lambda r: ActResult.from_json(r.json()),
        files={"video": video_part(video)},
        data=fields,
        idempotent=True,  # a rollout in the sim changes nothing on the server
    )


def download(url_or_path: str) -> Call[bytes]:
    return Call("GET", url_or_path, lambda r: r.content, idempotent=True)


def create_session(video: VideoInput) -> Call[SessionInfo]:
    return Call(
        "POST", "/act/sessions", lambda r: SessionInfo.from_json(r.json()), files={"video": video_part(video)}
    )


def step_session(session_id: str, observation: Sequence[float] | np.ndarray) -> Call[StepResult]:
    obs = np.asarray(observation, dtype=np.float64).reshape(-1).tolist()
    return Call(
        "POST",
        f"/act/sessions/{_seg(session_id)}/step",
        lambda r: StepResult.from_json(r.json()),
        json={"observation": obs},
    )


def delete_session(session_id: str) -> Call[Any]:
    return Call("DELETE", f"/act/sessions/{_seg(session_id)}", json_of, idempotent=True)
