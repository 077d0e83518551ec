"""Multipart form fields read as the OpenAPI document describes them (server/routes/_body.py)."""

from __future__ import annotations

import pytest
from fastapi.exceptions import RequestValidationError

from server.routes._body import body_and_video_doc, validate_fields
from server.schemas import ActOptions, ClipIn, ClipVideoFields, ImagineOptions


def test_an_integer_field_takes_the_text_of_an_integral_number():
    """JSON Schema's "integer" admits 3.0, so a generated client may write "3.0" or "1e2"."""
    assert validate_fields(ImagineOptions, {"candidates": "3.0"}).candidates == 3
    assert validate_fields(ActOptions, {"max_steps": "1e2", "seed": "7"}).max_steps == 100
    for bad in ("3.5", "1e400", "nan", "three"):
        with pytest.raises(RequestValidationError):
            validate_fields(ImagineOptions, {"candidates": bad})


def test_text_fields_keep_number_like_text():
    assert validate_fields(ClipVideoFields, {"task": "1e3", "id": "a1.0"}).task == "1e3"


def test_a_json_field_is_a_json_part_of_its_own_schema():
    media = body_and_video_doc(ClipIn, ClipVideoFields)["requestBody"]["content"]["multipart/form-data"]
    assert media["encoding"] == {"meta": {"contentType": "application/json"}}
    meta = media["schema"]["properties"]["meta"]  # optional: left out, never null (a form has no null)
    assert (meta["type"], meta["additionalProperties"]) == ("object", True) and "anyOf" not in meta
    assert validate_fields(ClipVideoFields, {"meta": '{"k": 1}'}).meta == {"k": 1}
    with pytest.raises(RequestValidationError):
        validate_fields(ClipVideoFields, {"meta": "not json"})
