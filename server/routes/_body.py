"""Fast JSON bodies: raw bytes validated by pydantic-core's own parser.

FastAPI parses a body with ``json.loads`` and then validates the Python objects;
for embedding arrays that is about 6x slower than ``model_validate_json`` on the
bytes (27 ms against 4.5 ms for a 240 x 256 episode here). Routes declare their
model through ``openapi_extra`` so /docs still shows it.
"""

from __future__ import annotations

import copy
from functools import partial
from typing import Any, TypeVar

from fastapi import HTTPException, Request
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, ValidationError
from starlette.concurrency import run_in_threadpool

M = TypeVar("M", bound=BaseModel)


def _inline_refs(schema: dict[str, Any]) -> dict[str, Any]:
    defs = schema.pop("$defs", {})

    def walk(node: Any) -> Any:
        if isinstance(node, dict):
            ref = node.get("$ref")
            if isinstance(ref, str) and ref.startswith("#/$defs/"):
                return walk(copy.deepcopy(defs[ref.split("/")[-1]]))
            return {k: walk(v) for k, v in node.items()}
        if isinstance(node, list):
            return [walk(v) for v in node]
        return node

    return walk(schema)


def body_doc(model: type[BaseModel]) -> dict[str, Any]:
    """``openapi_extra`` declaring ``model`` as the JSON request body."""
    schema = _inline_refs(model.model_json_schema())
    return {"requestBody": {"required": True, "content": {"application/json": {"schema": schema}}}}


def body_and_video_doc(model: type[BaseModel], form: type[BaseModel]) -> dict[str, Any]:
    """``openapi_extra``: a JSON ``model`` body, or multipart with a ``video`` file plus ``form`` fields."""
    doc = body_doc(model)
    fields = _inline_refs(form.model_json_schema())
    schema = {
        "type": "object",
        "required": ["video"],
        "properties": {
            "video": {"type": "string", "format": "binary", "description": "MP4, WebM, GIF or .npz"},
            **fields.get("properties", {}),
        },
    }
    doc["requestBody"]["content"]["multipart/form-data"] = {"schema": schema}
    return doc


def validate_fields(model: type[M], fields: dict[str, Any]) -> M:
    """Form fields -> ``model`` (lax: "4" is 4, "true" is True); 422 naming the bad fields."""
    try:
        return model.model_validate(fields)
    except ValidationError as exc:
        errors = [{**e, "loc": ("body", *e.get("loc", ()))} for e in exc.errors(include_url=False)]
        raise RequestValidationError(errors) from None


def is_json(content_type: str) -> bool:
    media = content_type.split(";", 1)[0].strip().lower()
    return media == "application/json" or (media.startswith("application/") and media.endswith("+json"))


async def parse_body(request: Request, model: type[M]) -> M:
    """The body as ``model``: 415 unless it is declared JSON, 413 before parsing when it holds
    more numbers than the limit (parsed, each costs ~40x its text), 422 naming bad fields.

    Parsing is strict (JSON types as declared: ``true`` or ``"1.0"`` is not a number).
    """
    content_type = request.headers.get("content-type", "")
    if not is_json(content_type):
        raise HTTPException(
            status_code=415,
            detail=f"{request.method} {request.url.path} takes application/json "
            f"(got content-type {content_type or 'none'!r})",
        )
    raw = await request.body()
    limit = request.app.state.rhyme.settings.max_json_values
    values = raw.count(b",") + 1  # an upper bound on the numbers in the body, in one fast pass
    if values > limit:
        raise HTTPException(
            status_code=413,
            detail=f"the JSON body holds up to {values} values; the limit is {limit} "
            "(split it into several requests)",
        )
    try:
        return await run_in_threadpool(partial(model.model_validate_json, raw, strict=True))
    except ValidationError as exc:
        errors = [{**e, "loc": ("body", *e.get("loc", ()))} for e in exc.errors(include_url=False)]
        raise RequestValidationError(errors) from None
