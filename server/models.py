"""Request and response bodies (pydantic v2); they make the OpenAPI docs at /docs."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from retrieval.distances.ot import MIN_REG
from retrieval.imagine import MAX_FRAMES_PER_SEGMENT, MAX_SEGMENTS

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
# NaN/Inf are accepted by the parser here and rejected with a message naming the frame.
Embeddings = Annotated[
    list[list[float]],
    Field(
        min_length=1,
        description="Embedding sequence [frames][dim]. Rows are L2-normalised on arrival; zero rows, "
        "NaN/Inf and ragged rows are rejected with 422.",
    ),
]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ClipIn(_Strict):
    embeddings: Embeddings
    id: str | None = Field(
        None, description="Clip id (1-128 of letters, digits, ._:@-); generated when absent."
    )
    task: str | None = Field(None, max_length=256)
    embodiment: str | None = Field(None, max_length=256)
    meta: dict[str, Any] | None = Field(None, description="Free JSON object stored with the clip.")


class ClipCreated(BaseModel):
    id: str


class ClipBatchIn(_Strict):
    clips: list[ClipIn] = Field(min_length=1)


class ClipBatchOut(BaseModel):
    ids: list[str] = Field(description="The new clips' ids, in request order.")


class ClipOut(BaseModel):
    id: str
    task: str | None
    embodiment: str | None
    meta: dict[str, Any]
    n_frames: int
    dim: int
    created_at: float
    embeddings: list[list[float]] | None = None


class ClipDeleted(BaseModel):
    id: str
    deleted: bool = True


class ImagineIn(_Strict):
    embeddings: Embeddings
    segments: int = Field(
        4, ge=1, le=MAX_SEGMENTS, description="Contiguous chunks; the remainder goes to the last."
    )
    frames_per_segment: int = Field(
        30, ge=1, le=MAX_FRAMES_PER_SEGMENT, description="Evenly spaced frames per chunk."
    )
    metric: Literal["ot", "tcc"] = "ot"
    exact: bool = Field(True, description="OT: certified equal to the exhaustive top-1. TCC: full scan.")
    include_embeddings: bool = Field(False, description="Return the concatenated clip embeddings.")
    reg: FiniteFloat | None = Field(
        None, ge=MIN_REG, le=10.0, description="Sinkhorn regularisation override."
    )
    candidates: int | None = Field(
        None, ge=1, le=1_000_000, description="Candidates per segment when exact=false."
    )


class SegmentOut(BaseModel):
    start: int
    end: int
    clip_id: str
    distance: float
    candidates_scored: int
    certified: bool = Field(description="True when the answer provably equals the exhaustive top-1.")
    task: str | None
    embodiment: str | None
    clip_frames: int


class ImagineOut(BaseModel):
    segments: list[SegmentOut]
    reg: float
    metric: str
    exact: bool
    frames_per_segment: int
    timings_ms: dict[str, float]
    unconverged_pairs: int
    recall_estimate: float | None = None
    embeddings: list[list[float]] | None = None


class Health(BaseModel):
    status: str
    clips: int
    dim: int | None
    encoder: str | None = None
    policy: str | None = None
