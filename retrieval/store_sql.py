"""The store's SQLite file: its schema and migrations, connections, and the statements on rows.

One table of clips and one of store metadata (``dim``, ``frames_per_clip``, ``schema_version``)::

    clips(key INTEGER PRIMARY KEY AUTOINCREMENT, clip_id TEXT UNIQUE, demonstrator, task,
          meta JSON, n_frames, embeddings BLOB float32 [n_frames, dim], resampled BLOB (NULL
          when n_frames == frames_per_clip), centroid BLOB float32 [dim], created_at)

Schema versions: 1 named the demonstrator column ``embodiment``; 2 names it ``demonstrator``.
``upgrade`` migrates a version-1 file in one transaction. Writers open the file in WAL mode
with ``synchronous=FULL``: a COMMIT has reached the disk before it returns.
"""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from retrieval.clips import PreparedClip

DB_NAME = "clips.sqlite"
SCHEMA_VERSION = 2  # 2: clips.embodiment renamed to clips.demonstrator

SCHEMA = """
CREATE TABLE IF NOT EXISTS store_meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS clips (
    key INTEGER PRIMARY KEY AUTOINCREMENT,
    clip_id TEXT NOT NULL UNIQUE,
    demonstrator TEXT,
    task TEXT,
    meta TEXT NOT NULL,
    n_frames INTEGER NOT NULL,
    embeddings BLOB NOT NULL,
    resampled BLOB,
    centroid BLOB NOT NULL,
    created_at REAL NOT NULL
);
"""


def connect(path: Path, writer: bool, read_only: bool) -> sqlite3.Connection:
    """A connection to the store file: the writer's (WAL, fsynced commits) or a reader's."""
    if writer:
        conn = sqlite3.connect(path, check_same_thread=False, isolation_level=None, timeout=30.0)
        conn.execute("PRAGMA journal_mode=WAL")
        # FULL: the WAL is fsynced at every commit, so an acknowledged write survives power loss.
        conn.execute("PRAGMA synchronous=FULL")
    else:
        uri = f"file:{path}?mode=ro" if read_only else f"file:{path}"
        conn = sqlite3.connect(uri, uri=True, check_same_thread=False, isolation_level=None, timeout=30.0)
    conn.execute("PRAGMA busy_timeout=30000")
    return conn


def create(conn: sqlite3.Connection) -> None:
    with conn:
        conn.executescript(SCHEMA)


def read_meta(conn: sqlite3.Connection) -> dict[str, str]:
    try:
        rows = conn.execute("SELECT key, value FROM store_meta").fetchall()
    except sqlite3.OperationalError:  # read-only open of a store created by a newer schema
        return {}
    return dict(rows)


def write_meta(conn: sqlite3.Connection, values: dict[str, Any]) -> None:
    conn.executemany(
        "INSERT OR REPLACE INTO store_meta (key, value) VALUES (?, ?)",
        [(k, str(v)) for k, v in values.items()],
    )


def clip_columns(conn: sqlite3.Connection) -> set[str]:
    return {row[1] for row in conn.execute("PRAGMA table_info(clips)")}


def demonstrator_column(conn: sqlite3.Connection) -> str:
    """The demonstrator column's name: ``embodiment`` in a version-1 file (read as it is)."""
    return "embodiment" if "embodiment" in clip_columns(conn) else "demonstrator"


def upgrade(conn: sqlite3.Connection, meta: dict[str, str]) -> None:
    """Migrate a store written by an older schema to ``SCHEMA_VERSION``, in one transaction."""
    legacy = "embodiment" in clip_columns(conn)  # version 1's name of the demonstrator column
    # No schema_version yet: a new store (written below), or version 1 if it has the old column.
    version = int(meta.get("schema_version", 1 if legacy else SCHEMA_VERSION))
    if version >= SCHEMA_VERSION:
        return
    conn.execute("BEGIN IMMEDIATE")
    try:
        if version < 2 and legacy:
            conn.execute("ALTER TABLE clips RENAME COLUMN embodiment TO demonstrator")
        write_meta(conn, {"schema_version": SCHEMA_VERSION})
        conn.execute("COMMIT")
    except BaseException:
        rollback(conn)
        raise
    meta["schema_version"] = str(SCHEMA_VERSION)


def rollback(conn: sqlite3.Connection) -> None:
    """Roll back the open transaction, if SQLite has not already (it has after SQLITE_FULL:
    a second ROLLBACK would fail with "no transaction is active")."""
    if conn.in_transaction:
        conn.execute("ROLLBACK")


def insert_rows(
    conn: sqlite3.Connection, prepared: Sequence[PreparedClip], first_dim: int | None
) -> list[int]:
    """Insert the rows in one transaction (``first_dim``: also record the store's dimension);
    their keys. On any error the transaction is rolled back and the error raised."""
    now = time.time()
    keys = []
    conn.execute("BEGIN IMMEDIATE")
    try:
        if first_dim is not None:
            write_meta(conn, {"dim": first_dim})
        for p in prepared:
            centroid = p.scored.mean(axis=0, dtype=np.float64).astype(np.float32)
            cur = conn.execute(
                "INSERT INTO clips (clip_id, demonstrator, task, meta, n_frames, embeddings, resampled, "
                "centroid, created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    p.clip_id,
                    p.clip.demonstrator,
                    p.clip.task,
                    p.meta_json,
                    len(p.embeddings),
                    p.embeddings.tobytes(),
                    None if p.resampled is None else p.resampled.tobytes(),
                    centroid.tobytes(),
                    now,
                ),
            )
            keys.append(int(cur.lastrowid))
        conn.execute("COMMIT")
    except BaseException:
        rollback(conn)
        raise
    return keys


def existing_ids(conn: sqlite3.Connection, ids: Sequence[str]) -> list[str]:
    return [c for c in ids if conn.execute("SELECT 1 FROM clips WHERE clip_id = ?", (c,)).fetchone()]


def delete_keys(conn: sqlite3.Connection, keys: Sequence[int]) -> None:
    """Delete rows by key in one transaction (rolled back on error)."""
    marks = ",".join("?" * len(keys))
    conn.execute("BEGIN IMMEDIATE")
    try:
        conn.execute(f"DELETE FROM clips WHERE key IN ({marks})", list(keys))
        conn.execute("COMMIT")
    except BaseException:
        rollback(conn)
        raise


def key_of(conn: sqlite3.Connection, clip_id: str) -> int | None:
    row = conn.execute("SELECT key FROM clips WHERE clip_id = ?", (clip_id,)).fetchone()
    return None if row is None else int(row[0])


def scored_batches(
    conn: sqlite3.Connection, column: str, batch: int
) -> Iterator[list[tuple[int, str, str | None, str | None, int, bytes]]]:
    """Every row as ``(key, clip_id, task, demonstrator, n_frames, scored copy)`` in key order,
    ``batch`` rows at a time (the scored copy: ``resampled``, or ``embeddings`` when NULL)."""
    cursor = conn.execute(
        f"SELECT key, clip_id, task, {column}, n_frames, "
        "CASE WHEN resampled IS NULL THEN embeddings ELSE resampled END FROM clips ORDER BY key"
    )
    while rows := cursor.fetchmany(batch):
        yield rows


def count(conn: sqlite3.Connection) -> int:
    return int(conn.execute("SELECT COUNT(*) FROM clips").fetchone()[0])


def clip_row(conn: sqlite3.Connection, column: str, clip_id: str, with_embeddings: bool) -> tuple | None:
    """``(clip_id, task, demonstrator, meta, n_frames, created_at[, embeddings])`` or None."""
    cols = f"clip_id, task, {column}, meta, n_frames, created_at" + (
        ", embeddings" if with_embeddings else ""
    )
    return conn.execute(f"SELECT {cols} FROM clips WHERE clip_id = ?", (clip_id,)).fetchone()


def embeddings_row(conn: sqlite3.Connection, clip_id: str) -> tuple[int, bytes] | None:
    return conn.execute("SELECT n_frames, embeddings FROM clips WHERE clip_id = ?", (clip_id,)).fetchone()


def counts(conn: sqlite3.Connection, column: str) -> list[tuple[str, str, int]]:
    """``(demonstrator, task, clips)`` per pair, None read as ""."""
    return conn.execute(
        f"SELECT COALESCE({column}, ''), COALESCE(task, ''), COUNT(*) FROM clips GROUP BY 1, 2 ORDER BY 1, 2"
    ).fetchall()


def clip_ids(conn: sqlite3.Connection) -> list[str]:
    return [r[0] for r in conn.execute("SELECT clip_id FROM clips ORDER BY key")]
