"""The HTTP contract in-process (FastAPI TestClient): every bad input is a 4xx with a reason."""

from __future__ import annotations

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
    assert client.get("/healthz").json() == {
        "status": "ok",
        "clips": 0,
        "dim": None,
        "encoder": None,
        "policy": None,
    }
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


NAN_BODY = b'{"embeddings": [[NaN' + b", 0.5" * (DIM - 1) + b"]]}"
INF_BODY = b'{"embeddings": [[1.0' + b", Infinity" * (DIM - 1) + b"]]}"


@pytest.mark.parametrize(
    ("path", "body", "status", "needle"),
    [
        ("/imagine", {"embeddings": []}, 422, "at least 1"),
        ("/imagine", {"embeddings": [[]]}, 422, "empty"),
        ("/imagine", {"embeddings": [[1.0] * 8] * 10}, 422, "dimension 8 but this store holds 16"),
        ("/imagine", {"embeddings": [[1.0] * DIM] * 3}, 422, "fewer than the 4 segments"),
        ("/imagine", {"embeddings": [[1.0] * DIM, [1.0]]}, 422, "rectangular"),
        ("/imagine", {"embeddings": [[0.0] * DIM] * 4}, 422, "zero vector"),
        ("/imagine", {"embeddings": [[1.0] * DIM] * 8, "metric": "l2"}, 422, "metric"),
        ("/imagine", {"embeddings": [[1.0] * DIM] * 8, "segments": 0}, 422, "segments"),
        ("/imagine", {"embeddings": [[1.0] * DIM] * 8, "reg": 0.0}, 422, "reg"),
        ("/imagine", {"embeddings": [[1.0] * DIM] * 8, "segmets": 3}, 422, "segmets"),
        ("/imagine", {"embeddings": [["a"] * DIM] * 8}, 422, "valid number"),
        ("/clips", {"embeddings": [[1.0] * 8] * 10}, 422, "dimension 8 but this store holds 16"),
        ("/clips", {"embeddings": [[1.0] * DIM], "id": "has space"}, 422, "clip id"),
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


def test_token_protects_writes_only(tmp_path, monkeypatch):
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
        assert c.post("/imagine", json=emb).status_code == 200  # reads need no token
        assert c.get(f"/clips/{cid}").status_code == 200
        assert c.delete(f"/clips/{cid}").status_code == 401
        assert c.delete(f"/clips/{cid}", headers={"Authorization": "Bearer s3cret"}).status_code == 200


def test_metrics_and_openapi(filled):
    client, world, _ = filled
    client.post("/imagine", json={"embeddings": _episode(world)})
    text = client.get("/metrics").text
    assert 'rhyme_http_requests_total{method="POST",route="/imagine",status="200"} 1' in text
    assert "rhyme_clips 40" in text
    assert 'rhyme_imagine_segments_total{metric="ot",mode="exact"} 4' in text
    spec = client.get("/openapi.json").json()
    assert {"/clips", "/clips/batch", "/clips/{clip_id}", "/imagine", "/healthz", "/metrics"} <= set(
        spec["paths"]
    )
