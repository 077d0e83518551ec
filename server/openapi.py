"""The OpenAPI document, with what only the running service knows written into it.

FastAPI builds the document from the routes once; ``install`` serves a copy in which every
embedding row (``embeddings: [[number]]``) has ``minItems = maxItems = D`` once the store's
dimension ``D`` is fixed (at creation with ``--dim``, or by its first clip), a session
step's ``observation`` has the loaded policy's ``obs_dim`` values, and the limits the
service is configured with (``/act``'s ``max_steps`` at most ``max_act_steps``) are the
schema's, so clients and fuzzers see what the service will check.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

from fastapi import FastAPI

STEP_PATH = "/act/sessions/{session_id}/step"


def with_embedding_width(document: dict[str, Any], dim: int) -> dict[str, Any]:
    """A copy of ``document`` whose ``embeddings`` arrays of number rows say each row has ``dim`` values."""
    out = copy.deepcopy(document)

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            emb = (
                node.get("properties", {}).get("embeddings")
                if isinstance(node.get("properties"), dict)
                else None
            )
            rows = emb.get("items") if isinstance(emb, dict) else None
            if (
                isinstance(rows, dict)
                and rows.get("type") == "array"
                and rows.get("items", {}).get("type") == "number"
            ):
                rows["minItems"] = rows["maxItems"] = int(dim)
            for value in node.values():
                walk(value)
        elif isinstance(node, list):
            for value in node:
                walk(value)

    walk(out)
    return out


def with_observation_width(document: dict[str, Any], obs_dim: int) -> dict[str, Any]:
    """A copy of ``document`` whose session step body says its ``observation`` has ``obs_dim`` values."""
    out = copy.deepcopy(document)
    body = out["paths"][STEP_PATH]["post"]["requestBody"]["content"]["application/json"]["schema"]
    body["properties"]["observation"]["minItems"] = body["properties"]["observation"]["maxItems"] = int(
        obs_dim
    )
    return out


def with_form_maximum(document: dict[str, Any], path: str, field: str, maximum: int) -> dict[str, Any]:
    """A copy of ``document`` whose multipart form of ``POST path`` says integer ``field`` <= ``maximum``."""
    out = copy.deepcopy(document)
    form = out["paths"][path]["post"]["requestBody"]["content"]["multipart/form-data"]["schema"]
    prop = form["properties"][field]
    for branch in prop.get("anyOf", [prop]):
        if branch.get("type") == "integer":
            branch["maximum"] = int(maximum)
    return out


def install(
    app: FastAPI, store_dim: Callable[[], int | None], obs_dim: Callable[[], int | None], max_act_steps: int
) -> None:
    """Serve FastAPI's document with what the running service knows: ``store_dim()`` and
    ``obs_dim()`` (None while unknown: no store width yet, no policy loaded)."""
    build = app.openapi  # FastAPI's builder (it caches the document it builds)

    def openapi() -> dict[str, Any]:
        document = with_form_maximum(build(), "/act", "max_steps", max_act_steps)
        if (width := obs_dim()) is not None:
            document = with_observation_width(document, width)
        dim = store_dim()
        return document if dim is None else with_embedding_width(document, dim)

    app.openapi = openapi  # type: ignore[method-assign]
