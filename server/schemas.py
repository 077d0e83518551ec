"""Request and response bodies (pydantic v2); they make the OpenAPI docs at /docs."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, Json, model_validator

from retrieval.distances.ot import MIN_REG
from retrieval.store import CLIP_ID_PATTERN

# Over HTTP a query's segments and frames per segment are bounded so that every request the
# schema admits stays within the default cost limits (segments x frames_per_segment <=
# RHYME_MAX_QUERY_POINTS, 8192; TCC's work with them); the library takes up to
# retrieval.imagine.MAX_SEGMENTS x MAX_FRAMES_PER_SEGMENT.
HTTP_MAX_SEGMENTS = 32
HTTP_MAX_FRAMES_PER_SEGMENT = 64
MAX_QUERY_FRAMES = 10_000  # RHYME_MAX_QUERY_FRAMES' default
MAX_BATCH_CLIPS = 10_000  # RHYME_MAX_BATCH_CLIPS' default

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


def _integral(value: Any) -> Any:
    """10.0 -> 10: JSON Schema's "integer" admits a number with no fractional part, and so
    does the service (bodies are parsed strictly: ``true`` and ``"10"`` stay refused)."""
    return int(value) if isinstance(value, float) and value.is_integer() else value


def json_int(**constraints: int) -> Any:
    """``int`` that also takes an integral float (``_integral``), with its bounds where JSON
    Schema sees them (bounds given beside a before-validator would be emitted as raw keys)."""
    return Annotated[int, Field(**constraints), BeforeValidator(_integral)]


# NaN/Inf are accepted by the parser here and rejected with a message naming the frame.
# A row of zeros has no direction and is refused; the schema says so ("not every value 0").
# A clip id a client may choose: the store's pattern, less the names of routes under /clips/.
RESERVED_CLIP_IDS = ("batch",)
CLIP_ID_DOC = (
    "Clip id (1-128 of letters, digits, ._:@-, not starting with a symbol; not "
    + ", ".join(RESERVED_CLIP_IDS)
    + "); generated when absent."
)
ClipId = Annotated[
    str,
    Field(
        pattern=CLIP_ID_PATTERN.pattern,
        json_schema_extra={"not": {"enum": list(RESERVED_CLIP_IDS)}},
        description=CLIP_ID_DOC,
    ),
]
# The same in a multipart form, without the "not": schemathesis cannot generate around a "not"
# in an object that holds a binary file (its coverage phase fails on the file's value).
ClipIdField = Annotated[str, Field(pattern=CLIP_ID_PATTERN.pattern, description=CLIP_ID_DOC)]
EmbeddingRow = Annotated[list[float], Field(min_length=1, json_schema_extra={"not": {"items": {"const": 0}}})]
Embeddings = Annotated[
    list[EmbeddingRow],
    Field(
        min_length=1,
        description="Embedding sequence [frames][dim] of JSON numbers (booleans and strings are "
        "refused). Rows are L2-normalised on arrival; zero rows, NaN/Inf and ragged rows are "
        "rejected with 422.",
    ),
]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


DEMONSTRATOR_DOC = "Who recorded the clip, e.g. sphere-easy or human."
EMBODIMENT_IN_DOC = "Deprecated name of demonstrator, still accepted; give one of the two."
EMBODIMENT_OUT_DOC = "Deprecated: the same value as demonstrator, kept for older clients."


class _DemonstratorIn(_Strict):
    """Takes ``demonstrator``, or ``embodiment`` (its deprecated name), not both (422; the
    schema says so: ``not: {required: [demonstrator, embodiment]}``)."""

    model_config = ConfigDict(
        extra="forbid", json_schema_extra={"not": {"required": ["demonstrator", "embodiment"]}}
    )

    @model_validator(mode="after")
    def _merge_embodiment(self) -> Any:
        old = self.__dict__.get("embodiment")  # not the attribute: reading it warns (deprecated)
        if old is not None:
            if self.demonstrator is not None:
                raise ValueError(
                    f"demonstrator {self.demonstrator!r} and embodiment {old!r} (its deprecated "
                    "name) both given: give demonstrator only"
                )
            self.demonstrator = old
        return self


class _DemonstratorOut(BaseModel):
    """Answers carry ``demonstrator`` and, for older clients, ``embodiment`` with the same value."""

    @model_validator(mode="after")
    def _copy_to_embodiment(self) -> Any:
        self.__dict__["embodiment"] = self.demonstrator
        return self


class ClipIn(_DemonstratorIn):
    embeddings: Embeddings
    id: ClipId | None = None
    task: str | None = Field(None, max_length=256)
    demonstrator: str | None = Field(None, max_length=256, description=DEMONSTRATOR_DOC)
    embodiment: str | None = Field(None, max_length=256, deprecated=True, description=EMBODIMENT_IN_DOC)
    meta: dict[str, Any] | None = Field(None, description="Free JSON object stored with the clip.")


class ClipCreated(BaseModel):
    id: str


class ClipBatchIn(_Strict):
    clips: list[ClipIn] = Field(min_length=1, max_length=MAX_BATCH_CLIPS)


class ClipBatchOut(BaseModel):
    ids: list[str] = Field(description="The new clips' ids, in request order.")


class ClipOut(_DemonstratorOut):
    id: str
    task: str | None
    demonstrator: str | None = Field(description=DEMONSTRATOR_DOC)
    embodiment: str | None = Field(None, deprecated=True, description=EMBODIMENT_OUT_DOC)
    meta: dict[str, Any]
    n_frames: int
    dim: int
    created_at: float
    embeddings: list[list[float]] | None = None


class ClipDeleted(BaseModel):
    id: str
    deleted: bool = True


class ImagineOptions(_Strict):
    """Everything of an /imagine request but the query (the form fields of a video upload)."""

    segments: json_int() = Field(
        4,
        ge=1,
        le=HTTP_MAX_SEGMENTS,
        description="Contiguous chunks; the remainder goes to the last. A query of fewer frames is cut "
        "into one chunk per frame.",
    )
    frames_per_segment: json_int() = Field(
        30, ge=1, le=HTTP_MAX_FRAMES_PER_SEGMENT, description="Evenly spaced frames per chunk."
    )
    metric: Literal["ot", "tcc"] = "ot"
    exact: bool = Field(True, description="OT: certified equal to the exhaustive top-1. TCC: full scan.")
    include_embeddings: bool = Field(False, description="Return the concatenated clip embeddings.")
    reg: FiniteFloat | None = Field(
        None, ge=MIN_REG, le=10.0, description="Sinkhorn regularisation override."
    )
    candidates: json_int(ge=1, le=1_000_000) | None = Field(
        None, description="Candidates per segment when exact=false."
    )


class ImagineIn(ImagineOptions):
    embeddings: Annotated[Embeddings, Field(max_length=MAX_QUERY_FRAMES)]


class ClipVideoFields(_DemonstratorIn):
    """Form fields of a ``POST /clips`` video upload beside the ``video`` file."""

    id: ClipIdField | None = None
    task: str | None = Field(None, max_length=256)
    demonstrator: str | None = Field(None, max_length=256, description=DEMONSTRATOR_DOC)
    embodiment: str | None = Field(None, max_length=256, deprecated=True, description=EMBODIMENT_IN_DOC)
    meta: Json[dict[str, Any]] | None = Field(
        None, description="A JSON object (the part holds its JSON text)."
    )


class SegmentOut(_DemonstratorOut):
    start: int
    end: int
    clip_id: str
    distance: float
    candidates_scored: int
    certified: bool = Field(description="True when the answer provably equals the exhaustive top-1.")
    task: str | None
    demonstrator: str | None = Field(description=DEMONSTRATOR_DOC)
    embodiment: str | None = Field(None, deprecated=True, description=EMBODIMENT_OUT_DOC)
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


class ClipFromVideo(BaseModel):
    id: str
    n_frames: int = Field(description="Frames of the upload after resampling to the control rate.")
    dim: int
    timings_ms: dict[str, float]


class EncoderInfo(BaseModel):
    path: str
    step: int
    dim: int
    image_size: int
    demonstrator: str | None


class PolicyInfo(BaseModel):
    path: str
    step: int | None
    mode: str | None
    demonstrator: str | None
    manifest: str | None
    head: str | None = None  # "chunk" or "diffusion"
    trained_with_encoder: str | None = None
    trained_with_encoder_step: int | None = None
    trained_with_encoder_digest: str | None = None  # training.encoder.identity: checked at load
    obs_dim: int
    action_dim: int
    obs_horizon: int
    action_horizon: int
    emb_dim: int


class StoreHealth(BaseModel):
    """Whether the store takes writes: ``writable`` false while its disk is full (since
    ``full_since``, Unix time), until a write succeeds again."""

    writable: bool
    full_since: float | None = None
    refused_writes: int = Field(description="Writes refused for lack of disk space since the start.")
    free_bytes: int | None = Field(description="Bytes free on the store's filesystem (None: unknown).")


class StoreSummary(BaseModel):
    clips: int
    dim: int | None
    demonstrators: dict[str, dict[str, int]] = Field(
        description='Clips per demonstrator and task (a clip without a demonstrator or task under "").'
    )


class PromptInfo(BaseModel):
    demonstrator: str = Field(description='Who recorded it: a demonstrator, or "robot".')
    index: int
    tasks: list[str] = Field(description="The held-out composition it shows, in order.")
    frames: int
    video_url: str


class PromptList(BaseModel):
    prompts: list[PromptInfo]


class Health(BaseModel):
    status: str
    clips: int
    dim: int | None
    encoder: EncoderInfo | None = None
    policy: PolicyInfo | None = None
    store: StoreHealth | None = None


# -- /act ----------------------------------------------------------------------------------


class ActOptions(_Strict):
    """Form fields of ``POST /act`` beside the ``video`` file."""

    seed: json_int() = Field(0, ge=0, le=2**31 - 1, description="Seed of the sim's start state.")
    max_steps: json_int(ge=1) | None = Field(
        None, description="Control steps (12.5 Hz) before the rollout stops; default 400."
    )
    return_video: bool = Field(False, description="Render the rollout and return an MP4 URL.")
    video_size: json_int(ge=32, le=512) | None = Field(None, description="Rollout video size in pixels.")


class ActOut(BaseModel):
    actions: list[list[float]] = Field(description="The executed actions [steps][9] (joint targets).")
    completed_tasks: list[str]
    steps: int
    seed: int
    prompt_frames: int
    timings_ms: dict[str, float] = Field(
        description="decode, encode, first_chunk (request start to the first action chunk), rollout, total; "
        "and the rollout's parts: wait (queued for a rollout place), policy, physics, render, video."
    )
    video_url: str | None = None
    video_error: str | None = Field(
        default=None, description="Why a requested rollout video was not kept (e.g. its disk is full)."
    )


class SessionCreated(BaseModel):
    session_id: str
    expires_at: float = Field(description="Unix time the session expires if left idle (each step renews it).")
    ttl_s: float
    prompt_frames: int
    obs_dim: int
    action_dim: int
    action_horizon: int
    timings_ms: dict[str, float]


class StepIn(_Strict):
    observation: list[FiniteFloat] = Field(description="The robot's state now: 30 floats, D4RL qpos layout.")


class StepOut(BaseModel):
    actions: list[list[float]] = Field(description="The next action chunk [action_horizon][9].")
    step: int = Field(description="Steps taken in this session, this one included.")
    expires_at: float
    timings_ms: dict[str, float]


class SessionDeleted(BaseModel):
    session_id: str
    deleted: bool = True
    steps: int


# -- errors ---------------------------------------------------------------------------------


class ValidationIssue(BaseModel):
    loc: list[str | int] = Field(description="Where: ['body', field, index...] or a parameter.")
    msg: str
    type: str


class ErrorOut(BaseModel):
    """Every 4xx/5xx body: ``detail`` is one sentence saying what was wrong, or, for a body
    that does not match its schema, one entry per offending field (at most 20, then a count)."""

    detail: str | list[ValidationIssue]


ERROR_MEANINGS: dict[int, str] = {
    400: "Malformed request (e.g. an invalid Content-Length header)",
    401: "A token is configured and the request has none (Authorization: Bearer <token>)",
    403: "Wrong token, or a write to a read-only store",
    404: "Unknown id (clip, session or rollout video), or expired",
    408: "The request body did not arrive within the body timeout (header timeouts close the "
    "connection with 408 before any route is chosen)",
    409: "Conflict with the service's state: duplicate id, empty store, no model loaded for this route",
    413: "Over a size or cost limit (body, upload, frames, decoded pixels, decode time, query size)",
    415: "Wrong content type (JSON routes take application/json; uploads multipart/form-data), "
    "or an upload that is not a video",
    422: "Well-formed but invalid: a field out of range, wrong embedding width, zero or non-finite rows",
    429: "Too many open sessions (in all, or for this client)",
    503: "Busy: the decoders, searches or rollouts are full; retry after Retry-After seconds",
    507: "The store's disk is full: nothing of this write was stored (reads, /imagine and /act keep "
    "working); retry once space is freed, no restart needed",
}


def error_responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    """``responses=`` for a route: each status it can answer besides success, with ``ErrorOut``."""
    out: dict[int | str, dict[str, Any]] = {}
    for code in codes:
        doc: dict[str, Any] = {"model": ErrorOut, "description": ERROR_MEANINGS[code]}
        if code == 503:
            doc["headers"] = {"Retry-After": {"schema": {"type": "integer"}, "description": "Seconds"}}
        if code == 401:
            doc["headers"] = {"WWW-Authenticate": {"schema": {"type": "string"}}}
        out[code] = doc
    return out


BODY_ERRORS = (400, 408, 413, 415, 422)  # any route that reads a body
GUARDED_ERRORS = (401, 403)  # any route that needs the token when one is set
