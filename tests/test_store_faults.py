"""The faults a store meets in the field: a full disk.

The store-level tests make SQLite run out of room with ``PRAGMA max_page_count`` (the same
``SQLITE_FULL`` a full filesystem gives), so they run anywhere. The end-to-end test fills a
real small filesystem (a tmpfs mounted for it, which needs root; skipped where mounting is
not allowed) under a real ``rhyme serve``.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import subprocess
import threading
import time
import uuid
from pathlib import Path

import httpx
import numpy as np
import pytest
from retrieval_fixtures import ServerProcess

from retrieval.faults import StoreFull, is_disk_full
from retrieval.store import ClipStore, NewClip

DIM = 16


def _clip(rng: np.random.Generator, frames: int = 30) -> np.ndarray:
    z = rng.normal(size=(frames, DIM)).astype(np.float32)
    return z / np.linalg.norm(z, axis=1, keepdims=True)


def _cap_pages(store: ClipStore, extra_pages: int) -> None:
    """Let the database grow by at most ``extra_pages`` pages from now on."""
    pages = store._conn.execute("PRAGMA page_count").fetchone()[0]
    store._conn.execute(f"PRAGMA max_page_count = {pages + extra_pages}")


def test_a_full_database_refuses_the_whole_batch_and_takes_writes_again_once_there_is_room(tmp_path):
    rng = np.random.default_rng(0)
    with ClipStore(tmp_path / "store", dim=DIM) as store:
        kept = store.add_many([NewClip(_clip(rng), f"c{i}") for i in range(20)])
        _cap_pages(store, 4)
        big = [NewClip(_clip(rng, 300), f"big{i}") for i in range(40)]  # far more than 4 pages
        with pytest.raises(StoreFull, match=r"out of disk space .* bytes free .* nothing of it is stored"):
            store.add_many(big)
        # nothing partial: no clip of the refused batch, in the table or the index
        assert len(store) == 20 and not any(c.startswith("big") for c in store.clip_ids())
        assert store.disk.full and store.disk.refused == 1
        # reads and searches keep working while the disk is full
        assert store.get("c3").clip_id == "c3" and len(store.fetch_embeddings(kept[:2])) == 2
        _cap_pages(store, 100_000)  # space freed
        store.add_many(big[:5])
        assert not store.disk.full and len(store) == 25
    with ClipStore(tmp_path / "store") as reopened:  # every acknowledged clip survives a restart
        assert set(reopened.clip_ids()) == set(kept) | {f"big{i}" for i in range(5)}


def test_disk_full_is_recognised_from_sqlite_and_from_the_os():
    import sqlite3

    assert is_disk_full(OSError(errno.ENOSPC, "No space left on device"))
    assert is_disk_full(sqlite3.OperationalError("database or disk is full"))
    assert not is_disk_full(sqlite3.OperationalError("database is locked"))
    assert not is_disk_full(OSError(errno.EACCES, "Permission denied"))


@contextlib.contextmanager
def small_filesystem(path: Path, megabytes: int):
    """A tmpfs of ``megabytes`` at ``path`` (root only); skips the test where it cannot mount."""
    path.mkdir(parents=True)
    try:
        subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={megabytes}m", "tmpfs", str(path)],
            check=True,
            capture_output=True,
            timeout=20,
        )
    except (OSError, subprocess.SubprocessError) as exc:
        pytest.skip(f"cannot mount a small filesystem here ({exc})")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True, timeout=20)


def _batch(rng: np.random.Generator, n: int, frames: int = 60) -> dict:
    return {
        "clips": [
            {"id": uuid.uuid4().hex, "embeddings": _clip(rng, frames).tolist(), "task": "kettle"}
            for _ in range(n)
        ]
    }


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_service_on_a_full_filesystem_answers_507_stays_healthy_and_recovers(tmp_path):
    rng = np.random.default_rng(1)
    with small_filesystem(tmp_path / "fs", 12) as fs:
        ballast = fs / "ballast"  # what an operator frees: all but ~1.5 MB of the filesystem
        free = os.statvfs(fs).f_bavail * os.statvfs(fs).f_frsize
        ballast.write_bytes(b"\0" * (free - 1_500_000))
        server = ServerProcess(fs / "store", ("--dim", str(DIM)))
        acknowledged: list[str] = []
        statuses: list[int] = []
        try:
            with httpx.Client(base_url=server.url, timeout=30) as http:
                for _ in range(200):
                    batch = _batch(rng, 8)
                    r = http.post("/clips/batch", json=batch)
                    statuses.append(r.status_code)
                    if r.status_code == 201 or r.status_code == 200:
                        acknowledged += r.json()["ids"]
                    else:
                        assert r.status_code == 507, r.text
                        assert "out of disk space" in r.json()["detail"]
                    health = http.get("/healthz")
                    assert health.status_code == 200
                    if r.status_code == 507:
                        body = health.json()
                        assert body["store"]["writable"] is False and body["store"]["refused_writes"] >= 1
                        assert body["status"].startswith("read-only")
                        break
                assert 507 in statuses and 500 not in statuses and acknowledged
                # reads and searches keep answering while full
                assert http.get(f"/clips/{acknowledged[0]}").status_code == 200
                query = {"embeddings": _clip(rng, 40).tolist(), "segments": 2, "frames_per_segment": 10}
                assert http.post("/imagine", json=query).status_code == 200
                metrics = http.get("/metrics").text
                assert (
                    "rhyme_store_full_refusals_total 1.0" in metrics and "rhyme_store_writable 0.0" in metrics
                )
                for _ in range(3):  # still full: refused again, never a 500
                    assert http.post("/clips/batch", json=_batch(rng, 8)).status_code == 507
                ballast.unlink()  # space freed, no restart
                r = http.post("/clips/batch", json=_batch(rng, 8))
                assert r.status_code in (200, 201), r.text
                acknowledged += r.json()["ids"]
                assert http.get("/healthz").json()["store"]["writable"] is True
        finally:
            server.stop()
        server = ServerProcess(fs / "store", ("--dim", str(DIM)))  # a restart keeps every acknowledged clip
        try:
            with httpx.Client(base_url=server.url, timeout=30) as http:
                assert http.get("/healthz").json()["clips"] == len(acknowledged)
                missing = [c for c in acknowledged if http.get(f"/clips/{c}").status_code != 200]
                assert not missing
        finally:
            server.stop()


# -- a damaged store ------------------------------------------------------------------------


def _store_with_clips(directory: Path, n: int, seed: int = 2) -> list[str]:
    rng = np.random.default_rng(seed)
    with ClipStore(directory, dim=DIM) as store:
        return store.add_many([NewClip(_clip(rng, 60), f"clip{i:04d}", task="kettle") for i in range(n)])


def _overwrite_pages(path: Path, first_page: int, pages: int) -> None:
    """Garbage over ``pages`` pages from ``first_page`` (the header page 0 left intact)."""
    page = 4096
    with open(path, "r+b") as fh:
        fh.seek(first_page * page)
        fh.write(np.random.default_rng(9).integers(0, 256, pages * page, dtype=np.uint8).tobytes())


def _rhyme(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    import sys

    from retrieval_fixtures import REPO

    return subprocess.run(
        [sys.executable, "-c", "from rhyme_cli import app; app()", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_a_sound_store_checks_clean_and_backs_up_to_a_store_that_opens(tmp_path):
    from retrieval.integrity import backup_store, check_store

    ids = _store_with_clips(tmp_path / "store", 50)
    report = check_store(tmp_path / "store")
    assert report.ok and report.clips == 50 and report.readable_rows == 50
    result = backup_store(tmp_path / "store", tmp_path / "copy")
    assert result["clips"] == 50 and not list((tmp_path / "copy").glob(".*partial"))
    with ClipStore(tmp_path / "copy", read_only=True) as copy:
        assert sorted(copy.clip_ids()) == sorted(ids)
    with pytest.raises(FileExistsError):
        backup_store(tmp_path / "store", tmp_path / "copy")  # never over another store


def test_a_row_whose_contents_are_wrong_is_named(tmp_path):
    import sqlite3

    from retrieval.integrity import check_store, recover_store

    _store_with_clips(tmp_path / "store", 10)
    with sqlite3.connect(tmp_path / "store" / "clips.sqlite") as conn:
        conn.execute("UPDATE clips SET embeddings = zeroblob(64) WHERE clip_id = 'clip0003'")
        conn.execute("UPDATE clips SET meta = '{not json' WHERE clip_id = 'clip0007'")
    report = check_store(tmp_path / "store")
    assert not report.ok and set(report.bad_rows) == {"clip0003", "clip0007"}
    assert "embeddings blob of 64 bytes" in report.bad_rows["clip0003"]
    result = recover_store(tmp_path / "store", tmp_path / "new")
    assert result["recovered"] == 8 and result["lost"] == 2
    with ClipStore(tmp_path / "new", read_only=True) as new:
        assert len(new) == 8 and "clip0003" not in new.clip_ids()


@pytest.mark.slow
def test_a_store_with_overwritten_pages_is_refused_in_one_line_checked_and_salvaged(tmp_path):
    ids = _store_with_clips(tmp_path / "store", 400)
    db = tmp_path / "store" / "clips.sqlite"
    pages = db.stat().st_size // 4096
    _overwrite_pages(db, pages // 2, 3)
    served = _rhyme("serve", "--store", str(tmp_path / "store"), "--port", "0", timeout=120)
    lines = [line for line in served.stderr.splitlines() if line.strip()]
    assert served.returncode == 2 and len(lines) == 1, served.stderr
    assert str(db) in lines[0] and f"rhyme store recover {tmp_path / 'store'} --out NEW" in lines[0]
    assert "Traceback" not in served.stderr + served.stdout
    check = _rhyme("store", "check", str(tmp_path / "store"), "--json")
    assert check.returncode == 1, check.stdout + check.stderr
    report = json.loads(check.stdout)
    assert report["ok"] is False and (
        report["file_errors"] or report["unreadable_keys"] or report["bad_rows"]
    )
    recover = _rhyme("store", "recover", str(tmp_path / "store"), "--out", str(tmp_path / "new"))
    assert recover.returncode == 0, recover.stderr
    result = json.loads(recover.stdout[: recover.stdout.rindex("}") + 1])
    assert 0 < result["recovered"] < len(ids) and result["recovered"] + result["lost"] >= len(ids) - 3
    assert _rhyme("store", "check", str(tmp_path / "new")).returncode == 0
    server = ServerProcess(tmp_path / "new", ("--dim", str(DIM)))
    try:
        health = httpx.get(server.url + "/healthz", timeout=10).json()
        assert health["clips"] == result["recovered"]
    finally:
        server.stop()


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_backup_taken_under_eight_writing_clients_holds_what_was_acknowledged_and_serves(tmp_path):
    server = ServerProcess(tmp_path / "store", ("--dim", str(DIM)))
    acknowledged: list[tuple[float, list[str]]] = []  # (when acknowledged, ids)
    stop = threading.Event()
    errors: list[str] = []

    def writer(seed: int) -> None:
        rng = np.random.default_rng(seed)
        with httpx.Client(base_url=server.url, timeout=60) as http:
            while not stop.is_set():
                r = http.post("/clips/batch", json=_batch(rng, 4, frames=30))
                if r.status_code in (200, 201):
                    acknowledged.append((time.monotonic(), r.json()["ids"]))
                else:
                    errors.append(f"{r.status_code} {r.text[:200]}")

    threads = [threading.Thread(target=writer, args=(s,)) for s in range(8)]
    try:
        for t in threads:
            t.start()
        time.sleep(3)
        started = time.monotonic()
        before = {i for when, ids in list(acknowledged) if when < started for i in ids}
        backup = _rhyme("store", "backup", str(tmp_path / "store"), "--out", str(tmp_path / "backup"))
        time.sleep(1)
    finally:
        stop.set()
        for t in threads:
            t.join(timeout=60)
        server.stop()
    assert backup.returncode == 0, backup.stderr
    assert not errors and len(before) > 0
    assert _rhyme("store", "check", str(tmp_path / "backup")).returncode == 0
    copy = ServerProcess(tmp_path / "backup", ("--dim", str(DIM)))
    try:
        with httpx.Client(base_url=copy.url, timeout=30) as http:
            assert http.get("/healthz").json()["clips"] >= len(before)
            missing = [i for i in sorted(before) if http.get(f"/clips/{i}").status_code != 200]
            assert not missing
    finally:
        copy.stop()


def test_a_backup_killed_before_it_completes_leaves_no_store_behind(tmp_path, monkeypatch):
    """The copy carries the store's name only once complete: a backup that dies before the
    rename (here: the rename raises, as a kill -9 would stop it there) leaves a partial file
    that no open mistakes for a store, the source untouched, and the next backup succeeds."""
    import retrieval.integrity as integrity

    ids = _store_with_clips(tmp_path / "store", 30)
    before = (tmp_path / "store" / "clips.sqlite").read_bytes()

    def killed(*_: object) -> None:
        raise KeyboardInterrupt("killed")

    monkeypatch.setattr(integrity.os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        integrity.backup_store(tmp_path / "store", tmp_path / "copy")
    assert not (tmp_path / "copy" / "clips.sqlite").exists()
    with pytest.raises(FileNotFoundError):
        ClipStore(tmp_path / "copy", read_only=True)
    assert (tmp_path / "store" / "clips.sqlite").read_bytes() == before
    monkeypatch.undo()
    assert integrity.backup_store(tmp_path / "store", tmp_path / "copy")["clips"] == len(ids)
    assert not list((tmp_path / "copy").glob(".*partial"))


pytest_plugins = ["act_fixtures"]


@pytest.mark.slow
def test_a_rollout_whose_video_finds_no_room_answers_without_it_and_says_why(
    tmp_path, monkeypatch, tiny_encoder_run, tiny_policy_run, prompt_video
):
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.rollout_videos import RolloutVideos
    from server.settings import Settings

    def no_room(self, frames, fps):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(RolloutVideos, "add", no_room)
    settings = Settings(
        store_dir=tmp_path / "store", encoder_run=tiny_encoder_run, policy_run=tiny_policy_run
    )
    with TestClient(create_app(settings)) as client:
        files = {"video": ("p.mp4", prompt_video.mp4.read_bytes())}
        r = client.post("/act", files=files, data={"max_steps": "16", "return_video": "true"})
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["video_url"] is None and "no space left" in body["video_error"]
        assert len(body["actions"]) == 16
        assert "rhyme_act_videos_unsaved_total 1.0" in client.get("/metrics").text
