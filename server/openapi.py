"""The OpenAPI document, with what only the running service knows written into it.

FastAPI builds the document from the routes once; ``install`` serves a copy in which every
embedding row (``embeddings: [[number]]``) has ``minItems = maxItems = D`` once the store's
dimension ``D`` is fixed (at creation with ``--dim``, or by its first clip), so clients
and fuzzers see the width the service will check.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

from fastapi import FastAPI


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


def install(app: FastAPI, store_dim: Callable[[], int | None]) -> None:
    build = app.openapi  # FastAPI's builder (it caches the document it builds)

    def openapi() -> dict[str, Any]:
        document = build()
        dim = store_dim()
        return document if dim is None else with_embedding_width(document, dim)

    app.openapi = openapi  # type: ignore[method-assign]
