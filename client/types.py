"""What the SDK returns: small typed records built from the service's JSON."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


def _array(rows: Any, width: int | None = None) -> np.ndarray:
    arr = np.asarray(rows, dtype=np.float32)
    if width is not None and arr.size == 0:
        arr = arr.reshape(0, width)
    return arr


@dataclass(frozen=True)
class Health:
    status: str
    clips: int
    dim: int | None
    encoder: dict[str, Any] | None  # path, step, dim, image_size, demonstrator
    policy: dict[str, Any] | None  # path, step, mode, demonstrator, manifest, horizons

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> Health:
        return cls(doc["status"], doc["clips"], doc.get("dim"), doc.get("encoder"), doc.get("policy"))


@dataclass(frozen=True)
class Clip:
    id: str
    task: str | None
    embodiment: str | None
    meta: dict[str, Any]
    n_frames: int
    dim: int
    created_at: float
    embeddings: np.ndarray | None = None

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> Clip:
        emb = doc.get("embeddings")
        return cls(
            doc["id"],
            doc.get("task"),
            doc.get("embodiment"),
            doc.get("meta") or {},
            doc["n_frames"],
            doc["dim"],
            doc["created_at"],
            None if emb is None else _array(emb, doc["dim"]),
        )


@dataclass(frozen=True)
class Segment:
    start: int
    end: int
    clip_id: str
    distance: float
    candidates_scored: int
    certified: bool
    task: str | None
    embodiment: str | None
    clip_frames: int


@dataclass(frozen=True)
class ImagineResult:
    segments: list[Segment]
    reg: float
    metric: str
    exact: bool
    frames_per_segment: int
    timings_ms: dict[str, float]
    unconverged_pairs: int
    recall_estimate: float | None
    embeddings: np.ndarray | None

    @property
    def clip_ids(self) -> list[str]:
        return [s.clip_id for s in self.segments]

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> ImagineResult:
        emb = doc.get("embeddings")
        return cls(
            [Segment(**s) for s in doc["segments"]],
            doc["reg"],
            doc["metric"],
            doc["exact"],
            doc["frames_per_segment"],
            doc.get("timings_ms", {}),
            doc.get("unconverged_pairs", 0),
            doc.get("recall_estimate"),
            None if emb is None else _array(emb),
        )


@dataclass(frozen=True)
class ActResult:
    actions: np.ndarray  # float32 [N, 9]: the executed joint targets
    completed_tasks: list[str]
    steps: int
    seed: int
    prompt_frames: int
    timings_ms: dict[str, float]
    video_url: str | None = None

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> ActResult:
        return cls(
            _array(doc["actions"], 9),
            list(doc["completed_tasks"]),
            doc["steps"],
            doc["seed"],
            doc["prompt_frames"],
            doc.get("timings_ms", {}),
            doc.get("video_url"),
        )


@dataclass(frozen=True)
class SessionInfo:
    session_id: str
    expires_at: float  # unix time, if left idle
    ttl_s: float
    prompt_frames: int
    obs_dim: int
    action_dim: int
    action_horizon: int
    timings_ms: dict[str, float] = field(default_factory=dict)

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> SessionInfo:
        return cls(**doc)


@dataclass(frozen=True)
class StepResult:
    actions: np.ndarray  # float32 [action_horizon, 9]: the next chunk
    step: int
    expires_at: float
    timings_ms: dict[str, float]

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> StepResult:
        return cls(_array(doc["actions"], 9), doc["step"], doc["expires_at"], doc.get("timings_ms", {}))
