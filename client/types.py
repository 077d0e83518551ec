"""What the SDK returns: small typed records built from the service's JSON."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np


def _array(rows: Any, width: int | None = None) -> np.ndarray:
    arr = np.asarray(rows, dtype=np.float32)
    if width is not None and arr.size == 0:
        arr = arr.reshape(0, width)
    return arr


def _demonstrator(doc: dict[str, Any]) -> str | None:
    """The clip's demonstrator; an older server calls it ``embodiment``."""
    return doc["demonstrator"] if "demonstrator" in doc else doc.get("embodiment")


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
    demonstrator: str | None  # who recorded it, e.g. "sphere-easy"
    meta: dict[str, Any]
    n_frames: int
    dim: int
    created_at: float
    embeddings: np.ndarray | None = None

    @property
    def embodiment(self) -> str | None:
        """Deprecated name of ``demonstrator``."""
        return self.demonstrator

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> Clip:
        emb = doc.get("embeddings")
        return cls(
            doc["id"],
            doc.get("task"),
            _demonstrator(doc),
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
    demonstrator: str | None  # who recorded the clip, e.g. "sphere-easy"
    clip_frames: int

    @property
    def embodiment(self) -> str | None:
        """Deprecated name of ``demonstrator``."""
        return self.demonstrator

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> Segment:
        names = {f.name for f in fields(cls)} - {"demonstrator"}  # and no keys this client does not know
        return cls(**{k: v for k, v in doc.items() if k in names}, demonstrator=_demonstrator(doc))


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
            [Segment.from_json(s) for s in doc["segments"]],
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
