"""The HTTP API only grows: everything in the committed OpenAPI document
(``docs/openapi.json``, written by ``rhyme serve --print-openapi``) is still served as it was.

A path or method, a parameter (its place, whether it is required, its type), a documented
status or a response or request schema's property may be added, never removed or changed;
a request body may not require a field it did not. After an addition, refresh the copy:
``rhyme serve --print-openapi > docs/openapi.json``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from server.app import create_app
from server.settings import Settings

REPO = Path(__file__).resolve().parents[1]
METHODS = ("get", "put", "post", "delete", "patch")


def _resolve(doc: dict, node: Any) -> Any:
    while isinstance(node, dict) and "$ref" in node:
        node = doc["components"]["schemas"][node["$ref"].rsplit("/", 1)[-1]]
    return node


def _types(doc: dict, schema: Any) -> set[str]:
    """The JSON types a schema admits (through refs and anyOf), for a change-of-type check."""
    schema = _resolve(doc, schema)
    if not isinstance(schema, dict):
        return set()
    if "anyOf" in schema:
        return set().union(*(_types(doc, s) for s in schema["anyOf"]))
    return {schema["type"]} if "type" in schema else {"object"}


def breaking_changes(old: dict, new: dict) -> list[str]:
    """What ``new`` removed or changed of ``old`` (an empty list: only additions)."""
    problems: list[str] = []
    for path, item in old["paths"].items():
        for method in (m for m in METHODS if m in item):
            where = f"{method.upper()} {path}"
            now = new["paths"].get(path, {}).get(method)
            if now is None:
                problems.append(f"{where} is gone")
                continue
            params = {(p["name"], p["in"]): p for p in now.get("parameters", [])}
            for p in item[method].get("parameters", []):
                q = params.get((p["name"], p["in"]))
                if q is None:
                    problems.append(f"{where}: parameter {p['name']} ({p['in']}) is gone")
                elif q.get("required", False) != p.get("required", False):
                    problems.append(f"{where}: parameter {p['name']} changed whether it is required")
                elif _types(new, q.get("schema")) != _types(old, p.get("schema")):
                    problems.append(f"{where}: parameter {p['name']} changed its type")
            gone = set(item[method].get("responses", {})) - set(now.get("responses", {}))
            problems += [f"{where}: status {code} is no longer documented" for code in sorted(gone)]
            problems += _body_changes(old, new, where, item[method], now)
    for name, schema in old.get("components", {}).get("schemas", {}).items():
        now = new.get("components", {}).get("schemas", {}).get(name)
        if now is None:
            problems.append(f"schema {name} is gone")
            continue
        for prop, spec in schema.get("properties", {}).items():
            if prop not in now.get("properties", {}):
                problems.append(f"schema {name}: property {prop} is gone")
            elif _types(new, now["properties"][prop]) != _types(old, spec):
                problems.append(f"schema {name}: property {prop} changed its type")
    return problems


def _body_changes(old: dict, new: dict, where: str, before: dict, after: dict) -> list[str]:
    out = []
    for kind, media in before.get("requestBody", {}).get("content", {}).items():
        now = after.get("requestBody", {}).get("content", {}).get(kind)
        if now is None:
            out.append(f"{where}: no longer takes {kind}")
            continue
        was = set(_resolve(old, media.get("schema", {})).get("required", []))
        required = set(_resolve(new, now.get("schema", {})).get("required", []))
        out += [f"{where}: {kind} now requires {field}" for field in sorted(required - was)]
    return out


def test_the_served_api_keeps_everything_the_committed_document_has(tmp_path):
    committed = json.loads((REPO / "docs" / "openapi.json").read_text())
    live = create_app(Settings(store_dir=tmp_path / "store")).openapi()
    assert len(committed["paths"]) >= 10  # the copy is the service's, not an empty stub
    assert breaking_changes(committed, live) == []


def test_a_removed_route_a_changed_parameter_and_a_new_required_field_are_caught(tmp_path):
    live = create_app(Settings(store_dir=tmp_path / "store")).openapi()
    changed = json.loads(json.dumps(live))
    del changed["paths"]["/healthz"]
    post = changed["paths"]["/imagine"]["post"]
    post["responses"].pop(next(iter(post["responses"])))
    schemas = changed["components"]["schemas"]
    health = schemas["Health"]
    health["properties"]["clips"] = {"type": "string"}
    body_schema = next(iter(changed["paths"]["/clips/batch"]["post"]["requestBody"]["content"].values()))[
        "schema"
    ]
    target = _resolve(changed, body_schema)
    target.setdefault("required", []).append("brand_new_field")
    problems = breaking_changes(live, changed)
    assert "GET /healthz is gone" in problems
    assert any(p.startswith("POST /imagine: status") for p in problems)
    assert "schema Health: property clips changed its type" in problems
    assert any("now requires brand_new_field" in p for p in problems)
    assert breaking_changes(live, live) == []


def test_the_document_carries_the_configured_rollout_limit(tmp_path):
    """A schema-valid max_steps is one the server runs: its configured maximum is the schema's."""
    for limit in (600, 50):
        live = create_app(Settings(store_dir=tmp_path / "store", max_act_steps=limit)).openapi()
        form = live["paths"]["/act"]["post"]["requestBody"]["content"]["multipart/form-data"]["schema"]
        max_steps = form["properties"]["max_steps"]  # optional: left out for the default, never null
        assert (max_steps["type"], max_steps["minimum"], max_steps["maximum"]) == ("integer", 1, limit)


def test_a_session_step_observation_has_the_loaded_policy_width(tmp_path):
    from server.openapi import STEP_PATH, with_observation_width

    live = create_app(Settings(store_dir=tmp_path / "store")).openapi()
    observation = with_observation_width(live, 30)["paths"][STEP_PATH]["post"]["requestBody"]["content"][
        "application/json"
    ]["schema"]["properties"]["observation"]
    assert (observation["minItems"], observation["maxItems"]) == (30, 30)
