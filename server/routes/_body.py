"""Fast JSON bodies: raw bytes validated by pydantic-core's own parser.

FastAPI parses a body with ``json.loads`` and then validates the Python objects;
for embedding arrays that is about 6x slower than ``model_validate_json`` on the
bytes (27 ms against 4.5 ms for a 240 x 256 episode here). Routes declare their
model through ``openapi_extra`` so /docs still shows it.
"""

from __future__ import annotations

import copy
from typing import Any, TypeVar

from fastapi import Request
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


async def parse_body(request: Request, model: type[M]) -> M:
    raw = await request.body()
    try:
        return await run_in_threadpool(model.model_validate_json, raw)
    except ValidationError as exc:
        errors = [{**e, "loc": ("body", *e.get("loc", ()))} for e in exc.errors(include_url=False)]
        raise RequestValidationError(errors) from None
