"""The HTTP contract in-process (FastAPI TestClient): every bad input is a 4xx with a reason."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from fastapi.testclient import TestClient
from retrieval_fixtures import small_clips, small_episodes

from server.app import create_app
from server.settings import Settings

DIM = 16


@pytest.fixture
def client(tmp_path):
    app = create_app(Settings(store_dir=tmp_path / "store", max_body_bytes=1_000_000, max_batch_clips=50))
    with TestClient(app) as c:
        yield c


@pytest.fixture
def filled(client):
    world, clips, tasks = small_clips(n=40, dim=DIM, frames=20)
    body = {
        "clips": [
            {"embeddings": c.tolist(), "id": f"c{i}", "task": str(t)}
            for i, (c, t) in enumerate(zip(clips, tasks, strict=True))
        ]
    }
    r = client.post("/clips/batch", json=body)
    assert r.status_code == 201, r.text
    return client, world, clips


def _episode(world) -> list[list[float]]:
    return small_episodes(world, 1)[0].tolist()


def test_health_insert_get_delete_roundtrip(client):
    health = client.get("/healthz").json()
    store = health.pop("store")
    assert health == {"status": "ok", "clips": 0, "dim": None, "encoder": None, "policy": None}
    assert store["writable"] is True and store["refused_writes"] == 0 and store["full_since"] is None
    assert store["free_bytes"] > 0
    emb = np.random.default_rng(0).standard_normal((7, DIM))
    r = client.post("/clips", json={"embeddings": emb.tolist(), "task": "kettle", "meta": {"k": [1, 2]}})
    assert r.status_code == 201
    cid = r.json()["id"]
    got = client.get(f"/clips/{cid}").json()
    assert (
        got["task"] == "kettle"
        and got["meta"] == {"k": [1, 2]}
        and got["n_frames"] == 7
        and got["dim"] == DIM
    )
    np.testing.assert_allclose(got["embeddings"], emb / np.linalg.norm(emb, axis=1, keepdims=True), atol=1e-6)
    assert client.get("/healthz").json()["clips"] == 1
    assert client.delete(f"/clips/{cid}").json() == {"id": cid, "deleted": True}
    assert client.get(f"/clips/{cid}").status_code == 404


def test_batch_answers_ids_in_request_order(client):
    _, clips, _ = small_clips(n=5, dim=DIM, frames=10)
    names = ["z", "a", "m", None, "b"]
    r = client.post(
        "/clips/batch",
        json={"clips": [{"embeddings": c.tolist(), "id": n} for c, n in zip(clips, names, strict=True)]},
    )
    ids = r.json()["ids"]
    assert ids[:3] == ["z", "a", "m"] and ids[4] == "b" and len(ids[3]) == 32


def test_imagine_answers_per_contract(filled):
    client, world, _ = filled
    r = client.post("/imagine", json={"embeddings": _episode(world), "include_embeddings": True})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["reg"] == 0.05 and body["metric"] == "ot" and body["exact"] is True
    assert len(body["segments"]) == 4 and {"total", "search"} <= set(body["timings_ms"])
    for seg in body["segments"]:
        assert {"start", "end", "clip_id", "distance", "candidates_scored", "certified"} <= set(seg)
    assert len(body["embeddings"]) == 4 * 20
    tcc = client.post("/imagine", json={"embeddings": _episode(world), "metric": "tcc", "segments": 2}).json()
    assert tcc["metric"] == "tcc" and all(s["candidates_scored"] == 40 for s in tcc["segments"])
    approx = client.post(
        "/imagine", json={"embeddings": _episode(world), "exact": False, "candidates": 5}
    ).json()
    assert all(s["candidates_scored"] == 5 for s in approx["segments"])


def test_demonstrator_takes_embodiment_as_its_deprecated_name(client):
    import warnings

    from fastapi.exceptions import RequestValidationError

    from server.routes._body import validate_fields
    from server.schemas import ClipVideoFields

    emb = np.random.default_rng(5).standard_normal((6, DIM)).tolist()
    for i, extra in enumerate(
        [
            {"demonstrator": "sphere-easy"},
            {"embodiment": "sphere-easy"},
        ]
    ):
        r = client.post("/clips", json={"embeddings": emb, "id": f"d{i}", **extra})
        assert r.status_code == 201, r.text
        got = client.get(f"/clips/d{i}", params={"embeddings": "false"}).json()
        assert got["demonstrator"] == got["embodiment"] == "sphere-easy"  # embodiment: for older clients
    r = client.post("/clips", json={"embeddings": emb, "demonstrator": "sphere-easy", "embodiment": "human"})
    assert r.status_code == 422 and "demonstrator 'sphere-easy' and embodiment 'human'" in r.text
    r = client.post("/clips", json={"embeddings": emb, "demonstrator": "a", "embodiment": "a"})
    assert r.status_code == 422 and "both given" in r.text  # one of the two, as the schema says
    r = client.post("/clips/batch", json={"clips": [{"embeddings": emb, "id": "d3", "embodiment": "human"}]})
    assert r.status_code == 201 and client.get("/clips/d3").json()["demonstrator"] == "human"
    answer = client.post("/imagine", json={"embeddings": emb, "segments": 1, "frames_per_segment": 6}).json()
    seg = answer["segments"][0]
    assert seg["demonstrator"] == seg["embodiment"] and seg["demonstrator"] in {"sphere-easy", "human"}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the routes never read the deprecated attribute
        assert validate_fields(ClipVideoFields, {"embodiment": "human"}).demonstrator == "human"
    with pytest.raises(RequestValidationError):
        validate_fields(ClipVideoFields, {"embodiment": "human", "demonstrator": "robot"})
    spec = client.get("/openapi.json").json()
    schemas = spec["components"]["schemas"]
    for name in ("ClipOut", "SegmentOut"):
        assert schemas[name]["properties"]["embodiment"]["deprecated"] is True
        assert "deprecated" not in schemas[name]["properties"]["demonstrator"]
    body = spec["paths"]["/clips"]["post"]["requestBody"]["content"]
    for media in ("application/json", "multipart/form-data"):
        props = body[media]["schema"]["properties"]
        assert props["embodiment"]["deprecated"] is True and "demonstrator" in props


NAN_BODY = b'{"embeddings": [[NaN' + b", 0.5" * (DIM - 1) + b"]]}"
INF_BODY = b'{"embeddings": [[1.0' + b", Infinity" * (DIM - 1) + b"]]}"


def test_a_query_shorter_than_its_segments_gets_one_segment_per_frame(filled):
    client, _, _ = filled
    rng = np.random.default_rng(3)
    r = client.post("/imagine", json={"embeddings": rng.standard_normal((3, DIM)).tolist(), "segments": 4})
    assert r.status_code == 200, r.text
    assert [(s["start"], s["end"]) for s in r.json()["segments"]] == [(0, 1), (1, 2), (2, 3)]


def test_integral_numbers_are_integers_as_json_schema_has_it(filled):
    client, _, _ = filled
    rng = np.random.default_rng(4)
    body = {"embeddings": rng.standard_normal((8, DIM)).tolist(), "segments": 2.0, "frames_per_segment": 4.0}
    r = client.post("/imagine", json=body)
    assert r.status_code == 200 and len(r.json()["segments"]) == 2, r.text
    r = client.post("/imagine", json={**body, "segments": 2.5})
    assert r.status_code == 422 and "valid integer" in r.text


@pytest.mark.parametrize(
    ("path", "body", "status", "needle"),
    [
        ("/imagine", {"embeddings": []}, 422, "at least 1"),
        ("/imagine", {"embeddings": [[]]}, 422, "at least 1 item"),  # refused by the schema itself
        ("/imagine", {"embeddings": [[True] * DIM] * 8}, 422, "valid number"),
        ("/clips", {"embeddings": [["1.0"] * DIM]}, 422, "valid number"),
        ("/imagine", {"embeddings": [[1.0] * DIM] * 8, "segments": True}, 422, "valid integer"),
        ("/imagine", {"embeddings": [[1.0] * 8] * 10}, 422, "dimension 8 but this store holds 16"),
        ("/imagine", {"embeddings": [[1.0] * DIM, [1.0]]}, 422, "rectangular"),
        ("/imagine", {"embeddings": [[0.0] * DIM] * 4}, 422, "zero vector"),
        ("/imagine", {"embeddings": [[1.0] * DIM] * 8, "metric": "l2"}, 422, "metric"),
        ("/imagine", {"embeddings": [[1.0] * DIM] * 8, "segments": 0}, 422, "segments"),
        ("/imagine", {"embeddings": [[1.0] * DIM] * 8, "reg": 0.0}, 422, "reg"),
        ("/imagine", {"embeddings": [[1.0] * DIM] * 8, "segmets": 3}, 422, "segmets"),
        ("/imagine", {"embeddings": [["a"] * DIM] * 8}, 422, "valid number"),
        ("/clips", {"embeddings": [[1.0] * 8] * 10}, 422, "dimension 8 but this store holds 16"),
        ("/clips", {"embeddings": [[1.0] * DIM], "id": "has space"}, 422, "should match pattern"),
        ("/clips", {"embeddings": [[1.0] * DIM], "id": "c1"}, 409, "already exists"),
        ("/clips/batch", {"clips": []}, 422, "at least 1"),
        ("/clips/batch", {"clips": [{"embeddings": [[1.0] * DIM]}] * 51}, 422, "at most 50 clips"),
    ],
)
def test_bad_input_gets_a_4xx_naming_the_problem(filled, path, body, status, needle):
    client, _, _ = filled
    r = client.post(path, json=body)
    assert r.status_code == status, r.text
    assert needle in str(r.json()["detail"])


@pytest.mark.parametrize(
    ("raw", "needle"), [(NAN_BODY, "non-finite"), (INF_BODY, "non-finite"), (b"{not json", "json")]
)
def test_nan_inf_and_broken_json_are_rejected(filled, raw, needle):
    client, _, _ = filled
    r = client.post("/imagine", content=raw, headers={"content-type": "application/json"})
    assert r.status_code == 422
    assert needle in str(r.json()["detail"]).lower()


def test_unknown_ids_and_empty_store(client, filled):
    c, _, _ = filled
    assert c.get("/clips/nope").status_code == 404
    assert "nope" in c.delete("/clips/nope").json()["detail"]


def test_imagine_on_an_empty_store_is_409(client):
    r = client.post("/imagine", json={"embeddings": [[1.0] * DIM] * 8})
    assert r.status_code == 409 and "no clips" in r.json()["detail"]


def test_oversize_body_is_413(client):
    big = {"embeddings": [[0.5] * DIM] * 20_000}  # ~ 1.6 MB of JSON
    r = client.post("/clips", json=big)
    assert r.status_code == 413 and "limit of 1000000 bytes" in r.json()["detail"]


def test_validation_errors_do_not_echo_huge_input(filled):
    client, _, _ = filled
    r = client.post("/imagine", json={"embeddings": [["x"] * DIM] * 100})
    assert r.status_code == 422
    assert len(r.text) < 5000  # capped list, no "input" echo


def test_token_guards_writes_and_costly_routes(tmp_path, monkeypatch):
    monkeypatch.setenv("RHYME_API_TOKEN", "s3cret")
    app = create_app(Settings.from_env(store_dir=tmp_path / "s"))
    emb = {"embeddings": [[1.0] * DIM] * 8}
    with TestClient(app) as c:
        r = c.post("/clips", json=emb)
        assert r.status_code == 401 and "Bearer" in r.json()["detail"]
        assert c.post("/clips", json=emb, headers={"Authorization": "Bearer wrong"}).status_code == 403
        ok = c.post("/clips", json=emb, headers={"Authorization": "Bearer s3cret"})
        assert ok.status_code == 201
        cid = ok.json()["id"]
        assert c.post("/imagine", json=emb).status_code == 401  # a search can cost seconds
        auth = {"Authorization": "Bearer s3cret"}
        assert c.post("/imagine", json=emb, headers=auth).status_code == 200
        assert c.post("/act/sessions/x/step", json={"observation": [0.0] * 30}).status_code == 401
        assert c.get(f"/clips/{cid}").status_code == 200  # cheap reads stay open
        assert c.get("/healthz").status_code == 200 and c.get("/metrics").status_code == 200
        assert c.delete(f"/clips/{cid}").status_code == 401
        assert c.delete(f"/clips/{cid}", headers={"Authorization": "Bearer s3cret"}).status_code == 200


def test_metrics_and_openapi(filled):
    client, world, _ = filled
    client.post("/imagine", json={"embeddings": _episode(world)})
    text = client.get("/metrics").text
    assert 'rhyme_http_requests_total{method="POST",route="/imagine",status="200"} 1' in text
    assert "rhyme_clips 40" in text
    assert 'rhyme_imagine_segments_total{metric="ot",mode="exact"} 4' in text
    from prometheus_client.parser import text_string_to_metric_families

    families = {f.name: f for f in text_string_to_metric_families(text)}  # the format parses
    assert {
        "process_cpu_seconds",
        "process_resident_memory_bytes",
        "rhyme_http_request_duration_seconds",
    } <= set(families)
    assert families["rhyme_http_request_duration_seconds"].type == "histogram"
    client.get("/docs")
    assert 'route="/docs"' in client.get("/metrics").text  # the docs pages are routes, not "unmatched"
    spec = client.get("/openapi.json").json()
    assert {"/clips", "/clips/batch", "/clips/{clip_id}", "/imagine", "/healthz", "/metrics"} <= set(
        spec["paths"]
    )


def test_json_bodies_need_a_json_content_type(filled):
    client, world, _ = filled
    body = json.dumps({"embeddings": [[1.0] * DIM] * 8})
    for ctype in ("text/plain", "application/x-www-form-urlencoded", None):
        headers = {"content-type": ctype} if ctype else {}
        r = client.post("/clips", content=body, headers=headers)
        assert r.status_code == 415 and "application/json" in r.json()["detail"], (ctype, r.text)
    ok = client.post("/clips", content=body, headers={"content-type": "application/json; charset=utf-8"})
    assert ok.status_code == 201


def test_a_body_of_many_numbers_is_refused_before_parsing(tmp_path):
    app = create_app(Settings.from_env(store_dir=tmp_path / "s", max_json_values=1000))
    with TestClient(app) as c:
        r = c.post("/clips", json={"embeddings": [[1.0] * DIM] * 100})  # 1,600 numbers
        assert r.status_code == 413 and "the limit is 1000" in r.json()["detail"]
        assert c.post("/clips", json={"embeddings": [[1.0] * DIM] * 10}).status_code == 201


def test_imagine_cost_limits_are_413(tmp_path):
    app = create_app(Settings.from_env(store_dir=tmp_path / "s", max_query_frames=50, max_query_points=64))
    with TestClient(app) as c:
        c.post("/clips", json={"embeddings": [[1.0] * DIM] * 8})
        r = c.post("/imagine", json={"embeddings": [[1.0] * DIM] * 51})
        assert r.status_code == 413 and "51 frames" in r.json()["detail"]
        r = c.post(
            "/imagine", json={"embeddings": [[1.0] * DIM] * 8, "segments": 4, "frames_per_segment": 30}
        )
        assert r.status_code == 413 and "4 x 30 = 120" in r.json()["detail"]
        ok = c.post(
            "/imagine", json={"embeddings": [[1.0] * DIM] * 8, "segments": 2, "frames_per_segment": 30}
        )
        assert ok.status_code == 200


def test_a_second_writer_on_one_store_is_refused(tmp_path):
    from retrieval.errors import StoreLocked
    from retrieval.store import ClipStore

    with ClipStore(tmp_path / "s", dim=DIM):
        with pytest.raises(StoreLocked, match="already open for writing"):
            ClipStore(tmp_path / "s", dim=DIM)
        ClipStore(tmp_path / "s", read_only=True).close()  # readers take no lock
    ClipStore(tmp_path / "s", dim=DIM).close()  # released on close


def test_healthz_hides_paths_from_callers_without_the_token(tmp_path, monkeypatch):
    from server.routes.health import _name_only

    assert _name_only("/srv/runs/enc-a") == "enc-a" and _name_only(None) is None
    monkeypatch.setenv("RHYME_API_TOKEN", "s3cret")
    app = create_app(Settings.from_env(store_dir=tmp_path / "s"))
    with TestClient(app) as c:
        assert str(tmp_path) not in c.get("/healthz").text


def test_a_tcc_query_whose_work_is_quadratic_is_bounded(tmp_path):
    app = create_app(Settings.from_env(store_dir=tmp_path / "s", max_tcc_work=20_000))
    with TestClient(app) as c:
        for _ in range(3):
            c.post("/clips", json={"embeddings": [[1.0] * DIM] * 8})
        q = {"embeddings": [[1.0] * DIM] * 8, "metric": "tcc", "segments": 2}
        r = c.post("/imagine", json={**q, "frames_per_segment": 60})  # 120 x 60 x 3 clips
        assert r.status_code == 413 and "(21600 units" in r.json()["detail"]
        assert c.post("/imagine", json={**q, "frames_per_segment": 30}).status_code == 200  # 60 x 30 x 3
        assert c.post("/imagine", json={**q, "frames_per_segment": 60, "metric": "ot"}).status_code == 200


def test_an_ot_search_that_the_bounds_cannot_prune_stops_at_its_budget(tmp_path):
    """Random clips and a random query: the certified search would score nearly every clip."""
    rng = np.random.default_rng(0)
    clips = [{"embeddings": rng.standard_normal((30, DIM)).tolist()} for _ in range(200)]
    query = {"embeddings": rng.standard_normal((120, DIM)).tolist(), "segments": 4}
    budget = 4 * 60 * 30 * 30  # 60 of the 200 clips per segment, 30 x 30 frames each
    app = create_app(Settings.from_env(store_dir=tmp_path / "s", max_ot_work=budget))
    with TestClient(app) as c:
        assert c.post("/clips/batch", json={"clips": clips}).status_code == 201
        r = c.post("/imagine", json=query)
        assert r.status_code == 413 and "search budget" in r.json()["detail"], r.text
        approx = c.post("/imagine", json={**query, "exact": False, "candidates": 32})  # 4 x 32 pairs
        assert approx.status_code == 200
    app = create_app(Settings.from_env(store_dir=tmp_path / "s", max_ot_work=10**12))
    with TestClient(app) as c:
        exact = c.post("/imagine", json=query).json()
    assert exact["segments"][0]["candidates_scored"] > 60  # it did need more than the budget


def test_the_docs_pages_load_their_assets_from_the_service_not_a_cdn(tmp_path):
    app = create_app(Settings.from_env(store_dir=tmp_path / "s"))
    with TestClient(app) as c:
        for page in ("/docs", "/redoc"):
            html = c.get(page)
            assert html.status_code == 200 and not re.findall(r"https?://", html.text)
            assets = re.findall(r'(?:src|href)="([^"]+\.(?:js|css|png))"', html.text)
            assert assets, html.text
            for asset in assets:  # every script and stylesheet the page needs, from the app itself
                assert asset.startswith("/"), asset
                r = c.get(asset)
                assert r.status_code == 200 and len(r.content) > 1000, asset
        assert c.get("/openapi.json").status_code == 200


def test_settings_come_from_rhyme_variables_typed_and_checked(monkeypatch, tmp_path):
    from pydantic import ValidationError
    from typer.testing import CliRunner

    from rhyme_cli import app as rhyme_app

    monkeypatch.setenv("RHYME_MAX_BODY_BYTES", "1000")
    monkeypatch.setenv("RHYME_AUDIT_RATE", "0.25")
    monkeypatch.setenv("RHYME_DIM", "")  # empty counts as unset
    monkeypatch.setenv("RHYME_STORE_DIR", str(tmp_path / "s"))
    settings = Settings.from_env(reg=0.1, dim=None)
    assert (settings.max_body_bytes, settings.audit_rate, settings.reg, settings.dim) == (
        1000,
        0.25,
        0.1,
        None,
    )
    assert settings.was_given("store_dir") and not settings.was_given("max_tcc_work")
    assert settings.replace(dim=8).dim == 8 and settings.dim is None  # frozen: a copy
    with pytest.raises(ValidationError):
        settings.__class__(max_sessions="many")
    monkeypatch.setenv("RHYME_MAX_BODY_BYTES", "lots")
    result = CliRunner().invoke(rhyme_app, ["serve"])
    assert result.exit_code == 2
    assert "max_body_bytes (RHYME_MAX_BODY_BYTES)" in result.output and "integer" in result.output
