"""The durable play-clip store: SQLite rows plus the search index built from them.

``DIR/clips.sqlite`` (``store_sql.py``: schema, migrations, WAL with ``synchronous=FULL``, so
a write's COMMIT has reached the disk before the call returns and the service acknowledges
it; a ``kill -9`` right after loses nothing acknowledged). A row holds a clip's id,
demonstrator, task, JSON ``meta``, embeddings (float32 ``[n_frames, D]``, unit rows), the copy
resampled to ``frames_per_clip`` frames that searches score, and its centroid. At open every
row's scored copy goes into the index (``store_index.py``: RAM, float16 or a file under
``DIR/index``, or Ray shards); inserts and deletes update SQLite first, then the index.

One writer per store: opening it for writing takes an exclusive lock on ``DIR/LOCK``
(``StoreLocked`` if another process, or another open store, holds it); read-only opens take
none. One dimension per store, fixed by ``dim`` or by the first clip and checked on every
write and query. A version-1 store (its demonstrator column named ``embodiment``) is migrated
the first time it is opened for writing; a read-only open reads it as it is.

A full disk: a write that finds no room raises ``StoreFull`` (``retrieval.faults``) having
written nothing, the store stays open and readable, and the next write after space is freed
succeeds; ``store.disk`` says whether the last write found the disk full.

Concurrency: writes are serialised by a mutex; reads use one SQLite connection per thread
(WAL readers never block the writer); the index has its own readers-writer lock. A delete
takes the index write lock across its commit, so a query that holds the read lock can still
fetch the full embeddings of every clip it found. A clip as it comes in and goes out, and
its checks: ``clips.py``.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import sqlite3
import tempfile
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from retrieval import store_sql as sql
from retrieval.clips import (
    CLIP_ID_PATTERN,
    MAX_CLIP_FRAMES,
    ClipRecord,
    NewClip,
    batch_label,
    check_clip_id,
    demonstrator_argument,
    prepare_clip,
)
from retrieval.errors import DimensionMismatch, DuplicateClip, ReadOnlyStore, UnknownClip
from retrieval.faults import DiskState, is_disk_full
from retrieval.index import STORAGES, ClipIndex, ClipInfo
from retrieval.locks import DirectoryLock
from retrieval.sharded import BACKENDS, ShardedIndex
from retrieval.store_index import EmptyIndex, load_rows, new_index
from retrieval.store_sql import DB_NAME, SCHEMA_VERSION

# The store's API: what callers import from here (the clip types live in clips.py).
__all__ = [
    "CLIP_ID_PATTERN",
    "DB_NAME",
    "DEFAULT_FRAMES_PER_CLIP",
    "INDEX_DIR",
    "MAX_CLIP_FRAMES",
    "SCHEMA_VERSION",
    "ClipRecord",
    "ClipStore",
    "NewClip",
    "check_clip_id",
    "demonstrator_argument",
]

INDEX_DIR = "index"  # the index file of an index_on_disk store (a cache)
DEFAULT_FRAMES_PER_CLIP = 30


def _write_of(n: int, part: str = "") -> str:
    """What a refused write was, for its 507: "a write of 8 clips (their index copies)"."""
    return f"a write of {n} clip{'' if n == 1 else 's'}{part}"


class ClipStore:
    """Durable clips and their search index; see the module docstring."""

    def __init__(
        self,
        directory: str | Path,
        dim: int | None = None,
        frames_per_clip: int | None = None,
        read_only: bool = False,
        progress: bool = False,
        index_storage: str = "float32",
        index_on_disk: bool = False,
        shards: int = 1,
        backend: str = "local",
    ) -> None:
        self.directory = Path(directory)
        self.read_only = read_only
        if index_storage not in STORAGES:
            raise ValueError(f"unknown index storage {index_storage!r}; choose one of {list(STORAGES)}")
        self.index_storage = index_storage
        self.index_on_disk = index_on_disk
        if shards < 1 or backend not in BACKENDS:
            raise ValueError(
                f"shards must be >= 1 and backend one of {list(BACKENDS)}, got {shards}, {backend!r}"
            )
        self.shards, self.backend = int(shards), backend
        self._index_dir: Path | None = None
        self.path = self.directory / DB_NAME
        if read_only:
            if not self.path.exists():
                raise FileNotFoundError(f"no clip store at {self.directory} ({DB_NAME} missing)")
        else:
            self.directory.mkdir(parents=True, exist_ok=True)
        # One writer per store: a second would hold an index that misses the first's writes.
        self._owner = None if read_only else DirectoryLock(self.directory)
        try:
            self._open(dim, frames_per_clip, progress)
        except BaseException:
            if self._owner is not None:
                self._owner.release()
            raise

    def _open(self, dim: int | None, frames_per_clip: int | None, progress: bool) -> None:
        read_only = self.read_only
        self.disk = DiskState(self.directory)
        self._write_lock = threading.Lock()
        self._local = threading.local()
        self._read_conns: list[sqlite3.Connection] = []
        self._conns_lock = threading.Lock()
        self._closed = False
        self._conn = sql.connect(self.path, writer=not read_only, read_only=read_only)
        if not read_only:
            sql.create(self._conn)
        meta = sql.read_meta(self._conn)
        if not read_only:
            sql.upgrade(self._conn, meta)
        # A read-only open of a version-1 store reads its column under the old name.
        self._demonstrator_column = sql.demonstrator_column(self._conn)
        self.dim = self._settle("dim", dim, meta)
        self.frames_per_clip = (
            self._settle("frames_per_clip", frames_per_clip, meta) or DEFAULT_FRAMES_PER_CLIP
        )
        if not read_only and "frames_per_clip" not in meta:
            sql.write_meta(
                self._conn, {"frames_per_clip": self.frames_per_clip, "schema_version": SCHEMA_VERSION}
            )
        self.index: ClipIndex | ShardedIndex | None = None
        if self.dim is not None:
            self.index = self._new_index(self.dim)
            self._load(progress)
        else:
            self.index = EmptyIndex(self.frames_per_clip)

    def _new_index(self, dim: int) -> ClipIndex | ShardedIndex:
        """The search index; with ``index_on_disk`` the clips live in a file, read with pread.

        The files are a cache rebuilt from SQLite at every open: under ``DIR/index`` for the
        writer (its lock covers them), in a private temporary folder for a read-only open.
        With ``shards > 1`` or ``backend="ray"`` the index is a ``ShardedIndex``
        (``retrieval.sharded``); SQLite stays the one durable copy either way.
        """
        if self.index_on_disk:
            if self.read_only:
                self._index_dir = Path(tempfile.mkdtemp(prefix="rhyme-index-"))
            else:
                self._index_dir = self.directory / INDEX_DIR
                shutil.rmtree(self._index_dir, ignore_errors=True)
        return new_index(
            dim, self.frames_per_clip, self.index_storage, self._index_dir, self.shards, self.backend
        )

    # -- connections ------------------------------------------------------------------------

    def _reader(self) -> sqlite3.Connection:
        if self._closed:
            raise RuntimeError("the store is closed")
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = sql.connect(self.path, writer=False, read_only=self.read_only)
            self._local.conn = conn
            with self._conns_lock:
                self._read_conns.append(conn)
        return conn

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with self._conns_lock:
            for conn in self._read_conns:
                conn.close()
            self._read_conns.clear()
        with self._write_lock:
            self._conn.close()
        if self.index is not None:
            self.index.close()
        if self._index_dir is not None:
            shutil.rmtree(self._index_dir, ignore_errors=True)
        if self._owner is not None:
            self._owner.release()

    def __enter__(self) -> ClipStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- store metadata ---------------------------------------------------------------------

    def _settle(self, name: str, asked: int | None, meta: dict[str, str]) -> int | None:
        stored = int(meta[name]) if name in meta else None
        if asked is not None and int(asked) < 1:
            raise ValueError(f"{name} must be positive, got {asked}")
        if stored is not None and asked is not None and int(asked) != stored:
            raise DimensionMismatch(
                f"the store at {self.directory} holds {name}={stored}; {asked} was asked for"
            )
        if stored is None and asked is not None and not self.read_only and name == "dim":
            with self._conn:
                sql.write_meta(self._conn, {"dim": int(asked)})
        return stored if stored is not None else (int(asked) if asked is not None else None)

    # -- loading ----------------------------------------------------------------------------

    def _load(self, progress: bool) -> None:
        assert self.dim is not None and self.index is not None
        load_rows(
            self.index,
            self._conn,
            self._demonstrator_column,
            self.frames_per_clip,
            self.dim,
            self.directory.name,
            progress,
        )

    # -- writes -----------------------------------------------------------------------------

    def add(
        self,
        embeddings: Any,
        clip_id: str | None = None,
        task: str | None = None,
        demonstrator: str | None = None,
        meta: dict[str, Any] | None = None,
        *,
        embodiment: str | None = None,
    ) -> str:
        """Insert one clip; returns its id once the row is durable (``embodiment=``: deprecated
        name of ``demonstrator=``)."""
        demonstrator = demonstrator_argument(demonstrator, embodiment)
        return self.add_many([NewClip(embeddings, clip_id, task, demonstrator, meta or {})])[0]

    def add_many(self, clips: Sequence[NewClip]) -> list[str]:
        """Insert clips atomically (all or none); returns their ids in order once durable."""
        if self.read_only:
            raise ReadOnlyStore(f"the store at {self.directory} is open read-only")
        if not clips:
            return []
        prepared = [
            prepare_clip(i, c, len(clips), self.dim, self.frames_per_clip) for i, c in enumerate(clips)
        ]
        ids = [p.clip_id for p in prepared]
        seen: set[str] = set()
        for clip_id in ids:
            if clip_id in seen:
                raise DuplicateClip(f"clip id {clip_id!r} appears twice in the request")
            seen.add(clip_id)
        widths = {p.embeddings.shape[1] for p in prepared}
        with self._write_lock:
            if self._closed:
                raise RuntimeError("the store is closed")
            dim = self.dim
            if dim is None:
                if len(widths) > 1:
                    raise DimensionMismatch(
                        f"clips in one request have different dimensions: {sorted(widths)}"
                    )
                dim = widths.pop()
            for i, p in enumerate(prepared):
                if p.embeddings.shape[1] != dim:
                    raise DimensionMismatch(
                        f"{batch_label(i, len(prepared))}embeddings have dimension {p.embeddings.shape[1]} "
                        f"but this store holds {dim}-d embeddings"
                    )
            keys = self._insert(prepared, dim if self.dim is None else None)
            if self.dim is None:
                self.dim = dim
                self.index = self._new_index(dim)
            resampled = np.stack([p.scored for p in prepared])
            infos = [
                ClipInfo(
                    key=k,
                    clip_id=p.clip_id,
                    n_frames=len(p.embeddings),
                    task=p.clip.task,
                    demonstrator=p.clip.demonstrator,
                )
                for k, p in zip(keys, prepared, strict=True)
            ]
            try:
                self.index.add(resampled, infos)
            except OSError as exc:  # an on-disk index out of room: take the rows back out
                if not is_disk_full(exc):
                    raise
                self._unwrite(keys)
                raise self.disk.refuse(_write_of(len(prepared), " (their index copies)")) from exc
        return ids

    def _unwrite(self, keys: list[int]) -> None:
        """Delete rows just committed whose index copies could not be written (best effort:
        rows a full disk keeps are indexed at the next open, which rebuilds the index)."""
        with contextlib.suppress(sqlite3.Error):
            sql.delete_keys(self._conn, keys)

    def _insert(self, prepared: list, first_dim: int | None) -> list[int]:
        """The rows in one transaction, then their keys; a clash or a full disk is named."""
        try:
            keys = sql.insert_rows(self._conn, prepared, first_dim)
        except sqlite3.IntegrityError as exc:
            clashing = sql.existing_ids(self._conn, [p.clip_id for p in prepared])
            raise DuplicateClip(f"clip id {clashing[0]!r} already exists" if clashing else str(exc)) from exc
        except BaseException as exc:
            if is_disk_full(exc):
                raise self.disk.refuse(_write_of(len(prepared))) from exc
            raise
        self.disk.wrote()
        return keys

    def delete(self, clip_id: str) -> None:
        """Delete one clip; raises UnknownClip when there is none with this id."""
        if self.read_only:
            raise ReadOnlyStore(f"the store at {self.directory} is open read-only")
        with self._write_lock:
            key = sql.key_of(self._conn, clip_id)
            if key is None:
                raise UnknownClip(f"no clip with id {clip_id!r}")
            # Hold the index write lock across the commit so no query sees a clip whose row is gone.
            with self.index.lock.write():
                try:
                    sql.delete_keys(self._conn, [key])
                except BaseException as exc:
                    if is_disk_full(exc):
                        raise self.disk.refuse(f"the deletion of {clip_id!r}") from exc
                    raise
                self.disk.wrote()
                self.index.remove_locked([key])

    # -- reads ------------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.index)

    def get(self, clip_id: str, with_embeddings: bool = True) -> ClipRecord:
        row = sql.clip_row(self._reader(), self._demonstrator_column, clip_id, with_embeddings)
        if row is None:
            raise UnknownClip(f"no clip with id {clip_id!r}")
        dim = int(self.dim or 0)
        emb = np.frombuffer(row[6], dtype=np.float32).reshape(row[4], dim) if with_embeddings else None
        return ClipRecord(
            clip_id=row[0],
            task=row[1],
            demonstrator=row[2],
            meta=json.loads(row[3]),
            n_frames=row[4],
            dim=dim,
            created_at=row[5],
            embeddings=emb,
        )

    def fetch_embeddings(self, clip_ids: Sequence[str]) -> list[np.ndarray]:
        """Full stored embeddings for each id, in order (ids may repeat)."""
        conn, found = self._reader(), {}
        for clip_id in dict.fromkeys(clip_ids):
            row = sql.embeddings_row(conn, clip_id)
            if row is None:
                raise UnknownClip(f"no clip with id {clip_id!r}")
            found[clip_id] = np.frombuffer(row[1], dtype=np.float32).reshape(row[0], int(self.dim or 0))
        return [found[c] for c in clip_ids]

    def counts(self) -> dict[str, dict[str, int]]:
        """``{demonstrator: {task: clips}}`` over the stored rows (None read as "")."""
        out: dict[str, dict[str, int]] = {}
        for demo, task, n in sql.counts(self._reader(), self._demonstrator_column):
            out.setdefault(demo, {})[task] = int(n)
        return out

    def clip_ids(self) -> list[str]:
        return sql.clip_ids(self._reader())

    def count_rows(self) -> int:
        """Rows in SQLite (equals ``len(self)`` unless a write is in flight)."""
        return sql.count(self._reader())

    def disk_bytes(self) -> int:
        return sum(p.stat().st_size for p in self.directory.glob(DB_NAME + "*") if p.is_file())
