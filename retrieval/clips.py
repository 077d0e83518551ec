"""A play clip as the store takes it and gives it back, and the checks a new one passes.

``NewClip`` is what a caller inserts (any array-like ``[T, D]``; rows are normalised), ``ClipRecord``
what a read returns; ``prepare_clip`` turns a ``NewClip`` into the row it will be: a checked id,
unit-row float32 embeddings, their copy resampled to the store's ``frames_per_clip`` (what the
search index scores) and the meta as JSON.
"""

from __future__ import annotations

import json
import re
import uuid
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from retrieval.embeddings import as_embedding_sequence
from retrieval.errors import DimensionMismatch, InvalidEmbeddings
from retrieval.resample import resample_frames

MAX_CLIP_FRAMES = 100_000
CLIP_ID_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._:@-]{0,127}$")


def demonstrator_argument(
    demonstrator: str | None, embodiment: str | None, stacklevel: int = 3
) -> str | None:
    """``demonstrator``, or the value given under its deprecated name ``embodiment`` (with a
    DeprecationWarning); TypeError when both are given."""
    if embodiment is None:
        return demonstrator
    if demonstrator is not None:
        raise TypeError("give demonstrator= only (embodiment= is its deprecated name), not both")
    warnings.warn("embodiment= is deprecated; use demonstrator=", DeprecationWarning, stacklevel=stacklevel)
    return embodiment


@dataclass(init=False)
class NewClip:
    """A clip to insert; ``embeddings`` any array-like ``[T, D]`` (rows are normalised on insert).

    ``embodiment=`` is accepted as the deprecated name of ``demonstrator=``.
    """

    embeddings: Any
    clip_id: str | None = None
    task: str | None = None
    demonstrator: str | None = None  # who recorded the clip, e.g. "sphere-easy"
    meta: dict[str, Any] = field(default_factory=dict)

    def __init__(
        self,
        embeddings: Any,
        clip_id: str | None = None,
        task: str | None = None,
        demonstrator: str | None = None,
        meta: dict[str, Any] | None = None,
        *,
        embodiment: str | None = None,
    ) -> None:
        self.embeddings = embeddings
        self.clip_id = clip_id
        self.task = task
        self.demonstrator = demonstrator_argument(demonstrator, embodiment)
        self.meta = {} if meta is None else meta

    @property
    def embodiment(self) -> str | None:
        """Deprecated name of ``demonstrator``."""
        return self.demonstrator


@dataclass(frozen=True)
class ClipRecord:
    clip_id: str
    task: str | None
    demonstrator: str | None
    meta: dict[str, Any]
    n_frames: int
    dim: int
    created_at: float
    embeddings: np.ndarray | None  # float32 [n_frames, dim], unit rows

    @property
    def embodiment(self) -> str | None:
        """Deprecated name of ``demonstrator``."""
        return self.demonstrator


def check_clip_id(clip_id: str) -> str:
    if not isinstance(clip_id, str) or not CLIP_ID_PATTERN.match(clip_id):
        raise InvalidEmbeddings(
            f"clip id {clip_id!r} is not valid: use 1-128 characters from letters, digits and ._:@- "
            "starting with a letter or digit"
        )
    return clip_id


@dataclass(frozen=True)
class PreparedClip:
    """A checked ``NewClip``: what one ``clips`` row will hold."""

    clip_id: str
    clip: NewClip
    embeddings: np.ndarray  # float32 [T, D], unit rows
    resampled: np.ndarray | None  # float32 [frames_per_clip, D]; None when T == frames_per_clip
    meta_json: str

    @property
    def scored(self) -> np.ndarray:
        """The copy the search index holds and scores."""
        return self.resampled if self.resampled is not None else self.embeddings


def prepare_clip(i: int, clip: NewClip, total: int, dim: int | None, frames_per_clip: int) -> PreparedClip:
    """``clip`` checked for a store of ``dim`` (None: not fixed yet) and ``frames_per_clip``:
    its id (generated when absent), unit-row embeddings, their resampled copy (None when the
    clip already has ``frames_per_clip`` frames) and its meta as JSON. ``i`` / ``total`` name
    the clip in a batch's errors."""
    label = batch_label(i, total)
    clip_id = check_clip_id(clip.clip_id) if clip.clip_id is not None else uuid.uuid4().hex
    emb = as_embedding_sequence(clip.embeddings, name=f"{label}embeddings", max_frames=MAX_CLIP_FRAMES)
    if dim is not None and emb.shape[1] != dim:
        raise DimensionMismatch(
            f"{label}embeddings have dimension {emb.shape[1]} but this store holds {dim}-d embeddings"
        )
    resampled = None
    if len(emb) != frames_per_clip:
        resampled = resample_frames(emb, frames_per_clip)  # the rule queries are resampled by
    for name in ("task", "demonstrator"):
        value = getattr(clip, name)
        if value is not None and (not isinstance(value, str) or len(value) > 256):
            raise InvalidEmbeddings(f"{label}{name} must be a string of at most 256 characters")
    try:
        meta_json = json.dumps(clip.meta or {}, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise InvalidEmbeddings(f"{label}meta must be a JSON object of finite values: {exc}") from exc
    return PreparedClip(clip_id, clip, emb, resampled, meta_json)


def batch_label(i: int, total: int) -> str:
    """How a batch's errors name its ``i``-th clip ("clip 3: "; nothing for a single clip)."""
    return f"clip {i}: " if total > 1 else ""
