"""The SQLite store: durability across reopen, one dimension, atomic batches, concurrency."""

from __future__ import annotations

import sqlite3
import threading
import time

import numpy as np
import pytest
from retrieval_fixtures import small_clips, small_episodes, unit_rows

from retrieval.errors import DimensionMismatch, DuplicateClip, InvalidEmbeddings, ReadOnlyStore, UnknownClip
from retrieval.imagine import imagine_demo
from retrieval.store import DB_NAME, SCHEMA_VERSION, ClipStore, NewClip


def test_clips_survive_reopen_with_metadata_and_normalised_rows(tmp_path):
    rng = np.random.default_rng(0)
    raw = rng.standard_normal((12, 8)) * 3.0  # not unit: normalised on insert
    with ClipStore(tmp_path) as store:
        cid = store.add(raw, task="kettle", demonstrator="sphere-easy", meta={"episode": 3})
        other = store.add(unit_rows(rng, 30, 8), clip_id="fixed-id")
    with ClipStore(tmp_path) as store:
        assert len(store) == 2 and store.dim == 8
        rec = store.get(cid)
        assert (rec.task, rec.demonstrator, rec.meta, rec.n_frames) == (
            "kettle",
            "sphere-easy",
            {"episode": 3},
            12,
        )
        np.testing.assert_allclose(
            rec.embeddings, raw / np.linalg.norm(raw, axis=1, keepdims=True), atol=1e-6
        )
        assert store.get(other).n_frames == 30
        assert store.clip_ids() == [cid, "fixed-id"]


def test_embodiment_is_a_deprecated_name_of_demonstrator(tmp_path):
    rng = np.random.default_rng(0)
    with pytest.warns(DeprecationWarning, match="demonstrator="):
        clip = NewClip(unit_rows(rng, 5, 8), task="kettle", embodiment="sphere-easy")
    assert clip.demonstrator == clip.embodiment == "sphere-easy"
    with pytest.raises(TypeError, match="not both"):
        NewClip(unit_rows(rng, 5, 8), demonstrator="a", embodiment="b")
    with ClipStore(tmp_path) as store:
        with pytest.warns(DeprecationWarning):
            cid = store.add(unit_rows(rng, 5, 8), embodiment="human")
        rec = store.get(cid)
        assert rec.demonstrator == rec.embodiment == "human"
        result = imagine_demo(store, unit_rows(rng, 4, 8), segments=1, frames_per_segment=4)
        assert result.segments[0].demonstrator == "human"
        assert result.to_dict()["segments"][0]["demonstrator"] == "human"


# The schema as version 1 wrote it (the demonstrator column was named ``embodiment``).
_SCHEMA_V1 = """
CREATE TABLE IF NOT EXISTS store_meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS clips (
    key INTEGER PRIMARY KEY AUTOINCREMENT,
    clip_id TEXT NOT NULL UNIQUE,
    embodiment TEXT,
    task TEXT,
    meta TEXT NOT NULL,
    n_frames INTEGER NOT NULL,
    embeddings BLOB NOT NULL,
    resampled BLOB,
    centroid BLOB NOT NULL,
    created_at REAL NOT NULL
);
"""


def _version_1_store(directory, emb: np.ndarray) -> None:
    directory.mkdir()
    conn = sqlite3.connect(directory / DB_NAME)
    with conn:
        conn.executescript(_SCHEMA_V1)
        conn.executemany(
            "INSERT INTO store_meta (key, value) VALUES (?, ?)",
            [("dim", str(emb.shape[1])), ("frames_per_clip", str(len(emb))), ("schema_version", "1")],
        )
        conn.execute(
            "INSERT INTO clips (clip_id, embodiment, task, meta, n_frames, embeddings, resampled, "
            "centroid, created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (
                "old",
                "sphere-easy",
                "kettle",
                '{"episode": 1}',
                len(emb),
                emb.tobytes(),
                None,
                emb.mean(axis=0).astype(np.float32).tobytes(),
                time.time(),
            ),
        )
    conn.close()


def _schema_of(directory) -> tuple[str, set[str]]:
    conn = sqlite3.connect(directory / DB_NAME)
    try:
        version = conn.execute("SELECT value FROM store_meta WHERE key = 'schema_version'").fetchone()[0]
        return version, {row[1] for row in conn.execute("PRAGMA table_info(clips)")}
    finally:
        conn.close()


def test_a_version_1_store_is_migrated_on_open_and_reopen_is_idempotent(tmp_path):
    rng = np.random.default_rng(4)
    emb = unit_rows(rng, 10, 8)
    path = tmp_path / "v1"
    _version_1_store(path, emb)
    with ClipStore(path, read_only=True) as store:  # read-only: read as it is, not migrated
        assert store.get("old").demonstrator == "sphere-easy"
    version, columns = _schema_of(path)
    assert version == "1" and "embodiment" in columns and "demonstrator" not in columns
    for _ in range(2):  # the second open finds version 2 and changes nothing
        with ClipStore(path) as store:
            rec = store.get("old")
            assert (rec.demonstrator, rec.task, rec.meta, rec.n_frames) == (
                "sphere-easy",
                "kettle",
                {"episode": 1},
                10,
            )
            np.testing.assert_allclose(rec.embeddings, emb)
            result = imagine_demo(store, emb, segments=1, frames_per_segment=10)
            assert result.segments[0].clip_id == "old"
            assert result.segments[0].demonstrator == "sphere-easy"
        version, columns = _schema_of(path)
        assert version == str(SCHEMA_VERSION) == "2"
        assert "demonstrator" in columns and "embodiment" not in columns
    with ClipStore(path) as store:  # and the migrated store takes new clips
        store.add(unit_rows(rng, 10, 8), clip_id="new", demonstrator="human")
        assert store.get("new").demonstrator == "human" and len(store) == 2


def test_dimension_is_fixed_by_first_clip_or_dim(tmp_path):
    rng = np.random.default_rng(1)
    with ClipStore(tmp_path / "a") as store:
        store.add(unit_rows(rng, 5, 8))
        with pytest.raises(DimensionMismatch, match="dimension 9 but this store holds 8"):
            store.add(unit_rows(rng, 5, 9))
    with ClipStore(tmp_path / "b", dim=16) as store:
        assert store.dim == 16
        with pytest.raises(DimensionMismatch):
            store.add(unit_rows(rng, 5, 8))
    with pytest.raises(DimensionMismatch, match="dim=16"):
        ClipStore(tmp_path / "b", dim=32)


@pytest.mark.parametrize(
    ("embeddings", "message"),
    [
        ([], "empty"),
        ([[1.0, float("nan")]], "non-finite"),
        ([[1.0, float("inf")]], "non-finite"),
        ([[0.0, 0.0], [1.0, 0.0]], "zero vector"),
        ([[1.0, 2.0], [1.0]], "rectangular"),
        ([1.0, 2.0], "2-D"),
    ],
)
def test_bad_embeddings_are_rejected_with_a_reason(tmp_path, embeddings, message):
    with ClipStore(tmp_path) as store, pytest.raises(InvalidEmbeddings, match=message):
        store.add(embeddings)


def test_extreme_but_finite_values_still_normalise(tmp_path):
    with ClipStore(tmp_path) as store:
        cid = store.add([[1e308, 1e308], [3e-5, 4e-5]])
        np.testing.assert_allclose(store.get(cid).embeddings, [[0.7071068, 0.7071068], [0.6, 0.8]], rtol=1e-6)


def test_batches_are_atomic_and_ids_unique(tmp_path):
    rng = np.random.default_rng(2)
    with ClipStore(tmp_path) as store:
        store.add(unit_rows(rng, 4, 8), clip_id="taken")
        with pytest.raises(DuplicateClip, match="taken"):
            store.add_many(
                [NewClip(unit_rows(rng, 4, 8), clip_id="new"), NewClip(unit_rows(rng, 4, 8), clip_id="taken")]
            )
        with pytest.raises(DuplicateClip, match="twice"):
            store.add_many(
                [NewClip(unit_rows(rng, 4, 8), clip_id="x"), NewClip(unit_rows(rng, 4, 8), clip_id="x")]
            )
        with pytest.raises(InvalidEmbeddings, match="clip 1: "):
            store.add_many([NewClip(unit_rows(rng, 4, 8)), NewClip([[np.nan] * 8])])
        with pytest.raises(InvalidEmbeddings, match="clip id"):
            store.add(unit_rows(rng, 4, 8), clip_id="bad id with spaces")
        assert len(store) == 1 and store.count_rows() == 1
        with pytest.raises(UnknownClip):
            store.get("new")


def test_delete_removes_from_rows_and_index(tmp_path):
    world, clips, _ = small_clips(n=20, dim=16)
    with ClipStore(tmp_path) as store:
        ids = store.add_many([NewClip(c) for c in clips])
        store.delete(ids[0])
        with pytest.raises(UnknownClip):
            store.delete(ids[0])
        assert len(store) == 19
        result = imagine_demo(store, clips[0], segments=1)
        assert result.segments[0].clip_id != ids[0]
    with ClipStore(tmp_path) as store:
        assert len(store) == 19 and ids[0] not in store.clip_ids()


def test_read_only_store_answers_but_refuses_writes(tmp_path):
    world, clips, _ = small_clips(n=10, dim=16)
    with ClipStore(tmp_path) as store:
        store.add_many([NewClip(c) for c in clips])
    with ClipStore(tmp_path, read_only=True) as store:
        assert len(store) == 10
        assert imagine_demo(store, clips[3], segments=1).segments[0].distance >= 0
        with pytest.raises(ReadOnlyStore):
            store.add(clips[0])
    with pytest.raises(FileNotFoundError):
        ClipStore(tmp_path / "missing", read_only=True)


def test_include_embeddings_returns_the_stored_clips_concatenated(tmp_path):
    world, clips, _ = small_clips(n=30, dim=16, frames=20)
    with ClipStore(tmp_path, frames_per_clip=10) as store:
        ids = store.add_many([NewClip(c) for c in clips])
        result = imagine_demo(store, small_episodes(world, 1)[0], include_embeddings=True)
        expected = np.concatenate([clips[ids.index(s.clip_id)] for s in result.segments])
        assert result.embeddings.shape == (4 * 20, 16)
        np.testing.assert_allclose(result.embeddings, expected, atol=1e-6)
        assert all(s.clip_frames == 20 for s in result.segments)


def test_concurrent_inserts_and_queries_stay_consistent(tmp_path):
    world, clips, _ = small_clips(n=240, dim=16)
    episodes = small_episodes(world, 4)
    errors: list[BaseException] = []
    seen: set[str] = set()
    with ClipStore(tmp_path) as store:
        store.add_many([NewClip(c, clip_id=f"seed{i}") for i, c in enumerate(clips[:40])])
        acknowledged: set[str] = {f"seed{i}" for i in range(40)}
        lock = threading.Lock()

        def writer(offset: int) -> None:
            try:
                for i in range(40 + offset, 240, 4):
                    cid = store.add(clips[i], clip_id=f"c{i}")
                    with lock:
                        acknowledged.add(cid)
                    if i % 20 == 0:
                        store.delete(cid)
                        with lock:
                            acknowledged.discard(cid)
            except BaseException as exc:  # surfaced below
                errors.append(exc)

        def reader() -> None:
            try:
                for _ in range(25):
                    for ep in episodes:
                        res = imagine_demo(store, ep, include_embeddings=True)
                        for seg in res.segments:
                            seen.add(seg.clip_id)
                        assert res.embeddings.shape[0] == sum(s.clip_frames for s in res.segments)
            except BaseException as exc:
                errors.append(exc)

        threads = [threading.Thread(target=writer, args=(k,)) for k in range(4)]
        threads += [threading.Thread(target=reader) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert not errors, errors
        assert seen <= {f"seed{i}" for i in range(40)} | {f"c{i}" for i in range(40, 240)}
        assert set(store.clip_ids()) == acknowledged
        assert len(store) == store.count_rows() == len(acknowledged)
        # After the dust settles the certified answer equals brute force over what is stored.
        from retrieval.distances import sinkhorn_distances
        from retrieval.imagine import prepare_query

        queries, _ = prepare_query(episodes[0], 16, 4, 30)
        res = imagine_demo(store, episodes[0])
        emb = store.index.embeddings
        for q, seg in zip(queries, res.segments, strict=True):
            best = int(np.argmin(sinkhorn_distances(q, emb)))
            assert store.index.info(best).clip_id == seg.clip_id
