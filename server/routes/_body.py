"""Fast JSON bodies: raw bytes validated by pydantic-core's own parser.

FastAPI parses a body with ``json.loads`` and then validates the Python objects;
for embedding arrays that is about 6x slower than ``model_validate_json`` on the
bytes (27 ms against 4.5 ms for a 240 x 256 episode here). Routes declare their
model through ``openapi_extra`` so /docs still shows it.
"""

from __future__ import annotations

import copy
import math
from functools import partial
from typing import Any, TypeVar, get_args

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


def video_form(form: type[BaseModel] | None = None) -> dict[str, Any]:
    """The multipart media type of a ``video`` file plus ``form``'s fields, as OpenAPI states
    them: a field holding JSON text is a JSON part (``encoding``), and an optional field is
    left out rather than sent as null (a form has no null: its text "null" is no number)."""
    properties, encoding = {}, {}
    fields = _inline_refs(form.model_json_schema()) if form is not None else {}
    for name, prop in fields.get("properties", {}).items():
        prop, is_json_text = _json_part(prop)
        properties[name] = _without_null(prop)
        if is_json_text:
            encoding[name] = {"contentType": "application/json"}
    schema = {
        "type": "object",
        "required": ["video"],
        "properties": {
            "video": {
                "type": "string",
                "format": "binary",
                "description": "MP4, WebM, GIF or .npz of frames",
            },
            **properties,
        },
    }
    return {"schema": schema, **({"encoding": encoding} if encoding else {})}


def body_and_video_doc(model: type[BaseModel], form: type[BaseModel]) -> dict[str, Any]:
    """``openapi_extra``: a JSON ``model`` body, or multipart with a ``video`` file plus ``form`` fields."""
    doc = body_doc(model)
    doc["requestBody"]["content"]["multipart/form-data"] = video_form(form)
    return doc


def _without_null(prop: dict[str, Any]) -> dict[str, Any]:
    branches = prop.get("anyOf")
    if not branches:
        return prop
    kept = [b for b in branches if b.get("type") != "null"]
    out = {
        k: v for k, v in prop.items() if k not in ("anyOf", "default") or (k == "default" and v is not None)
    }
    return {**kept[0], **out} if len(kept) == 1 else {**out, "anyOf": kept}


def _json_part(prop: dict[str, Any]) -> tuple[dict[str, Any], bool]:
    """A form field that holds JSON text (pydantic's ``Json[T]``: a string with
    ``contentMediaType: application/json``) as OpenAPI states a multipart part of JSON: the
    value's own schema, with the part's content type in the media type's ``encoding``."""

    def unwrap(node: Any) -> Any:
        if isinstance(node, dict) and node.get("contentMediaType") == "application/json":
            return node.get("contentSchema", {})
        if isinstance(node, dict) and "anyOf" in node:
            return {**node, "anyOf": [unwrap(b) for b in node["anyOf"]]}
        return node

    out = unwrap(prop)
    return out, out != prop


def _takes_int(annotation: Any) -> bool:
    """Whether a field's type admits an ``int`` (through Optional, Union and Annotated)."""
    if annotation is int:
        return True
    return any(_takes_int(arg) for arg in get_args(annotation) if arg is not bool)


def _integral_text(value: Any) -> Any:
    """ "3.0" / "1e3" -> "3" / "1000": a form's text of an integral number. JSON Schema's
    "integer" admits 3.0, so a client generated from the schema may write it; anything else
    is left to pydantic (and refused there when it is no integer)."""
    if not isinstance(value, str) or not any(c in value for c in ".eE"):
        return value
    try:
        number = float(value)
    except ValueError:
        return value
    return str(int(number)) if math.isfinite(number) and number.is_integer() else value


def validate_fields(model: type[M], fields: dict[str, Any]) -> M:
    """Form fields -> ``model`` (lax: "4" is 4, "true" is True, an integer field's "4.0" is 4);
    422 naming the bad fields."""
    ints = {name for name, f in model.model_fields.items() if _takes_int(f.annotation)}
    fields = {k: _integral_text(v) if k in ints else v for k, v in fields.items()}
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
