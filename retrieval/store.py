"""The durable play-clip store: SQLite rows plus the in-memory search index.

Layout: ``DIR/clips.sqlite`` in WAL mode with ``synchronous=FULL``, so a write's
COMMIT has reached the disk (WAL fsync) before the call returns and before the
service acknowledges it; a ``kill -9`` right after loses nothing acknowledged.

Rows hold the clip's id, demonstrator (who recorded it, e.g. ``sphere-easy``), task, free JSON ``meta``, its embeddings as
stored (float32 ``[n_frames, D]``, unit rows), the resampled copy used for scoring
(``frames_per_clip`` evenly spaced frames; NULL when the clip already has exactly
that many frames, to not store it twice) and the copy's centroid. On open every
row's resampled copy is loaded into a ``ClipIndex`` (dense array + exact FAISS
index over centroids); inserts and deletes update SQLite first, then the index. The
index holds the copies as float32 in RAM by default; ``index_storage="float16"`` halves
them and ``index_on_disk`` keeps them in a file under
``DIR/index``, rebuilt at every open, so a store can outgrow RAM (docs/BENCHMARKS.md).

One writer per store: opening it for writing takes an exclusive lock on ``DIR/LOCK``
(``StoreLocked`` if another process, or another open store, holds it); read-only opens
take none.

One dimension per store: fixed by ``dim`` at creation or by the first clip, kept in
the ``store_meta`` table, and checked on every write and query.

Schema versions (``schema_version`` in ``store_meta``): 1 named the demonstrator column
``embodiment``; 2 names it ``demonstrator``. Opening a version-1 store for writing renames
the column in one transaction and records version 2; a read-only open reads it as it is.

A full disk: a write that finds no room raises ``StoreFull`` (``retrieval.faults``) having
written nothing (SQLite rolls the transaction back), the store stays open and readable, and
the next write after space is freed succeeds; ``store.disk`` says whether the last write
found the disk full.

Concurrency: writes are serialised by a mutex; reads use one SQLite connection per
thread (WAL readers never block the writer); the index has its own readers-writer
lock. A delete takes the index write lock across its commit, so a query that holds
the read lock can still fetch the full embeddings of every clip it found.
"""

from __future__ import annotations

import contextlib
import json
import re
import shutil
import sqlite3
import tempfile
import threading
import time
import uuid
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from retrieval.embeddings import as_embedding_sequence
from retrieval.errors import DimensionMismatch, DuplicateClip, InvalidEmbeddings, ReadOnlyStore, UnknownClip
from retrieval.faults import DiskState, is_disk_full
from retrieval.index import STORAGES, ClipIndex, ClipInfo
from retrieval.locks import DirectoryLock
from retrieval.resample import resample_frames
from retrieval.sharded import BACKENDS, ShardedIndex

DB_NAME = "clips.sqlite"
INDEX_DIR = "index"  # the index file of an index_on_disk store (a cache)
SCHEMA_VERSION = 2  # 2: clips.embodiment renamed to clips.demonstrator
DEFAULT_FRAMES_PER_CLIP = 30
MAX_CLIP_FRAMES = 100_000
CLIP_ID_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._:@-]{0,127}$")
_LOAD_BATCH = 2048

_SCHEMA = """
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


def demonstrator_argument(
    demonstrator: str | None, embodiment: str | None, stacklevel: int = 3
) -> str | None:
    """``demonstrator``, or the value given under its deprecated name ``embodiment`` (with a
    DeprecationWarning); TypeError when both are given."""
    if embodiment is None:
        return demonstrator
    if demonstrator is not None:
        raise TypeError("give demonstrator= only (embodiment= is its deprecated name), not both")
    warnings.warn("embodiment= is deprecated; use demonstrator=", DeprecationWarning, stacklevel=stacklevel)
    return embodiment


@dataclass(init=False)
class NewClip:
    """A clip to insert; ``embeddings`` any array-like ``[T, D]`` (rows are normalised on insert).

    ``embodiment=`` is accepted as the deprecated name of ``demonstrator=``.
    """

    embeddings: Any
    clip_id: str | None = None
    task: str | None = None
    demonstrator: str | None = None  # who recorded the clip, e.g. "sphere-easy"
    meta: dict[str, Any] = field(default_factory=dict)

    def __init__(
        self,
        embeddings: Any,
        clip_id: str | None = None,
        task: str | None = None,
        demonstrator: str | None = None,
        meta: dict[str, Any] | None = None,
        *,
        embodiment: str | None = None,
    ) -> None:
        self.embeddings = embeddings
        self.clip_id = clip_id
        self.task = task
        self.demonstrator = demonstrator_argument(demonstrator, embodiment)
        self.meta = {} if meta is None else meta

    @property
    def embodiment(self) -> str | None:
        """Deprecated name of ``demonstrator``."""
        return self.demonstrator


@dataclass(frozen=True)
class ClipRecord:
    clip_id: str
    task: str | None
    demonstrator: str | None
    meta: dict[str, Any]
    n_frames: int
    dim: int
    created_at: float
    embeddings: np.ndarray | None  # float32 [n_frames, dim], unit rows

    @property
    def embodiment(self) -> str | None:
        """Deprecated name of ``demonstrator``."""
        return self.demonstrator


def check_clip_id(clip_id: str) -> str:
    if not isinstance(clip_id, str) or not CLIP_ID_PATTERN.match(clip_id):
        raise InvalidEmbeddings(
            f"clip id {clip_id!r} is not valid: use 1-128 characters from letters, digits and ._:@- "
            "starting with a letter or digit"
        )
    return clip_id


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
        self._conn = self._connect(writer=not read_only)
        if not read_only:
            with self._conn:
                self._conn.executescript(_SCHEMA)
        meta = self._read_meta()
        if not read_only:
            self._upgrade(meta)
        # A read-only open of a version-1 store reads its column under the old name.
        self._demonstrator_column = "embodiment" if "embodiment" in self._clip_columns() else "demonstrator"
        self.dim = self._settle("dim", dim, meta)
        self.frames_per_clip = (
            self._settle("frames_per_clip", frames_per_clip, meta) or DEFAULT_FRAMES_PER_CLIP
        )
        if not read_only and "frames_per_clip" not in meta:
            self._write_meta({"frames_per_clip": self.frames_per_clip, "schema_version": SCHEMA_VERSION})
        self.index: ClipIndex | ShardedIndex | None = None
        if self.dim is not None:
            self.index = self._new_index(self.dim)
            self._load(progress)
        else:
            self.index = _EmptyIndex(self.frames_per_clip)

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
        if self.shards > 1 or self.backend != "local":
            return ShardedIndex(
                dim,
                self.frames_per_clip,
                shards=self.shards,
                backend=self.backend,  # type: ignore[arg-type]
                storage=self.index_storage,
                directory=self._index_dir,
            )
        return ClipIndex(dim, self.frames_per_clip, storage=self.index_storage, directory=self._index_dir)

    # -- connections ------------------------------------------------------------------------

    def _connect(self, writer: bool) -> sqlite3.Connection:
        if writer:
            conn = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None, timeout=30.0)
            conn.execute("PRAGMA journal_mode=WAL")
            # FULL: the WAL is fsynced at every commit, so an acknowledged write survives power loss.
            conn.execute("PRAGMA synchronous=FULL")
        else:
            uri = f"file:{self.path}?mode=ro" if self.read_only else f"file:{self.path}"
            conn = sqlite3.connect(uri, uri=True, check_same_thread=False, isolation_level=None, timeout=30.0)
        conn.execute("PRAGMA busy_timeout=30000")
        return conn

    def _reader(self) -> sqlite3.Connection:
        if self._closed:
            raise RuntimeError("the store is closed")
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = self._connect(writer=False)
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

    def _read_meta(self) -> dict[str, str]:
        try:
            rows = self._conn.execute("SELECT key, value FROM store_meta").fetchall()
        except sqlite3.OperationalError:  # read-only open of a store created by a newer schema
            return {}
        return dict(rows)

    def _clip_columns(self) -> set[str]:
        return {row[1] for row in self._conn.execute("PRAGMA table_info(clips)")}

    def _upgrade(self, meta: dict[str, str]) -> None:
        """Migrate a store written by an older schema to ``SCHEMA_VERSION``, in one transaction."""
        legacy = "embodiment" in self._clip_columns()  # version 1's name of the demonstrator column
        # No schema_version yet: a new store (written below), or version 1 if it has the old column.
        version = int(meta.get("schema_version", 1 if legacy else SCHEMA_VERSION))
        if version >= SCHEMA_VERSION:
            return
        conn = self._conn
        conn.execute("BEGIN IMMEDIATE")
        try:
            if version < 2 and legacy:
                conn.execute("ALTER TABLE clips RENAME COLUMN embodiment TO demonstrator")
            self._write_meta({"schema_version": SCHEMA_VERSION})
            conn.execute("COMMIT")
        except BaseException:
            _rollback(conn)
            raise
        meta["schema_version"] = str(SCHEMA_VERSION)

    def _write_meta(self, values: dict[str, Any]) -> None:
        self._conn.executemany(
            "INSERT OR REPLACE INTO store_meta (key, value) VALUES (?, ?)",
            [(k, str(v)) for k, v in values.items()],
        )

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
                self._write_meta({"dim": int(asked)})
        return stored if stored is not None else (int(asked) if asked is not None else None)

    # -- loading ----------------------------------------------------------------------------

    def _load(self, progress: bool) -> None:
        from tqdm import tqdm

        assert self.dim is not None
        count = self._conn.execute("SELECT COUNT(*) FROM clips").fetchone()[0]
        self.index.reserve(max(count, 1))
        frames, dim = self.frames_per_clip, self.dim
        cursor = self._conn.execute(
            f"SELECT key, clip_id, task, {self._demonstrator_column}, n_frames, "
            "CASE WHEN resampled IS NULL THEN embeddings ELSE resampled END FROM clips ORDER BY key"
        )
        with tqdm(
            total=count, desc=f"loading {self.directory.name}", unit="clip", disable=not progress
        ) as bar:
            while rows := cursor.fetchmany(_LOAD_BATCH):
                blob = b"".join(r[5] for r in rows)
                arr = np.frombuffer(blob, dtype=np.float32).reshape(len(rows), frames, dim)
                infos = [
                    ClipInfo(key=r[0], clip_id=r[1], task=r[2], demonstrator=r[3], n_frames=r[4])
                    for r in rows
                ]
                self.index.add(arr, infos)
                bar.update(len(rows))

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
        prepared = [self._prepare(i, c, len(clips)) for i, c in enumerate(clips)]
        ids = [p[0] for p in prepared]
        seen: set[str] = set()
        for clip_id in ids:
            if clip_id in seen:
                raise DuplicateClip(f"clip id {clip_id!r} appears twice in the request")
            seen.add(clip_id)
        widths = {p[2].shape[1] for p in prepared}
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
                if p[2].shape[1] != dim:
                    raise DimensionMismatch(
                        f"{_label(i, len(prepared))}embeddings have dimension {p[2].shape[1]} "
                        f"but this store holds {dim}-d embeddings"
                    )
            keys = self._insert_rows(prepared, dim, first=self.dim is None)
            if self.dim is None:
                self.dim = dim
                self.index = self._new_index(dim)
            resampled = np.stack([p[3] if p[3] is not None else p[2] for p in prepared])
            infos = [
                ClipInfo(
                    key=k, clip_id=p[0], n_frames=len(p[2]), task=p[1].task, demonstrator=p[1].demonstrator
                )
                for k, p in zip(keys, prepared, strict=True)
            ]
            try:
                self.index.add(resampled, infos)
            except OSError as exc:  # an on-disk index out of room: take the rows back out
                if not is_disk_full(exc):
                    raise
                self._unwrite(keys)
                raise self.disk.refuse(f"{len(prepared)} clip(s) (their index copies)") from exc
        return ids

    def _unwrite(self, keys: list[int]) -> None:
        """Delete rows just committed whose index copies could not be written (best effort:
        rows a full disk keeps are indexed at the next open, which rebuilds the index)."""
        marks = ",".join("?" * len(keys))
        with contextlib.suppress(sqlite3.Error):
            self._conn.execute(f"DELETE FROM clips WHERE key IN ({marks})", keys)

    def _prepare(self, i: int, clip: NewClip, total: int) -> tuple:
        label = _label(i, total)
        clip_id = check_clip_id(clip.clip_id) if clip.clip_id is not None else uuid.uuid4().hex
        emb = as_embedding_sequence(clip.embeddings, name=f"{label}embeddings", max_frames=MAX_CLIP_FRAMES)
        if self.dim is not None and emb.shape[1] != self.dim:
            raise DimensionMismatch(
                f"{label}embeddings have dimension {emb.shape[1]} but this store holds {self.dim}-d embeddings"
            )
        resampled = None
        if len(emb) != self.frames_per_clip:
            resampled = resample_frames(emb, self.frames_per_clip)  # the rule queries are resampled by
        for name in ("task", "demonstrator"):
            value = getattr(clip, name)
            if value is not None and (not isinstance(value, str) or len(value) > 256):
                raise InvalidEmbeddings(f"{label}{name} must be a string of at most 256 characters")
        try:
            meta_json = json.dumps(clip.meta or {}, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise InvalidEmbeddings(f"{label}meta must be a JSON object of finite values: {exc}") from exc
        return clip_id, clip, emb, resampled, meta_json

    def _insert_rows(self, prepared: list[tuple], dim: int, first: bool) -> list[int]:
        conn = self._conn
        now = time.time()
        keys = []
        conn.execute("BEGIN IMMEDIATE")
        try:
            if first:
                self._write_meta({"dim": dim})
            for clip_id, clip, emb, resampled, meta_json in prepared:
                scored = resampled if resampled is not None else emb
                centroid = scored.mean(axis=0, dtype=np.float64).astype(np.float32)
                cur = conn.execute(
                    "INSERT INTO clips (clip_id, demonstrator, task, meta, n_frames, embeddings, resampled, "
                    "centroid, created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (
                        clip_id,
                        clip.demonstrator,
                        clip.task,
                        meta_json,
                        len(emb),
                        emb.tobytes(),
                        None if resampled is None else resampled.tobytes(),
                        centroid.tobytes(),
                        now,
                    ),
                )
                keys.append(int(cur.lastrowid))
            conn.execute("COMMIT")
        except sqlite3.IntegrityError as exc:
            _rollback(conn)
            clashing = self._existing_ids([p[0] for p in prepared])
            raise DuplicateClip(f"clip id {clashing[0]!r} already exists" if clashing else str(exc)) from exc
        except BaseException as exc:
            _rollback(conn)
            if is_disk_full(exc):
                raise self.disk.refuse(f"{len(prepared)} clip(s)") from exc
            raise
        self.disk.wrote()
        return keys

    def _existing_ids(self, ids: list[str]) -> list[str]:
        found = []
        for clip_id in ids:
            if self._conn.execute("SELECT 1 FROM clips WHERE clip_id = ?", (clip_id,)).fetchone():
                found.append(clip_id)
        return found

    def delete(self, clip_id: str) -> None:
        """Delete one clip; raises UnknownClip when there is none with this id."""
        if self.read_only:
            raise ReadOnlyStore(f"the store at {self.directory} is open read-only")
        with self._write_lock:
            row = self._conn.execute("SELECT key FROM clips WHERE clip_id = ?", (clip_id,)).fetchone()
            if row is None:
                raise UnknownClip(f"no clip with id {clip_id!r}")
            # Hold the index write lock across the commit so no query sees a clip whose row is gone.
            with self.index.lock.write():
                self._conn.execute("BEGIN IMMEDIATE")
                try:
                    self._conn.execute("DELETE FROM clips WHERE key = ?", (row[0],))
                    self._conn.execute("COMMIT")
                except BaseException as exc:
                    _rollback(self._conn)
                    if is_disk_full(exc):
                        raise self.disk.refuse(f"the deletion of {clip_id!r}") from exc
                    raise
                self.disk.wrote()
                self.index.remove_locked([row[0]])

    # -- reads ------------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.index)

    def get(self, clip_id: str, with_embeddings: bool = True) -> ClipRecord:
        cols = f"clip_id, task, {self._demonstrator_column}, meta, n_frames, created_at" + (
            ", embeddings" if with_embeddings else ""
        )
        row = self._reader().execute(f"SELECT {cols} FROM clips WHERE clip_id = ?", (clip_id,)).fetchone()
        if row is None:
            raise UnknownClip(f"no clip with id {clip_id!r}")
        dim = int(self.dim or 0)
        emb = None
        if with_embeddings:
            emb = np.frombuffer(row[6], dtype=np.float32).reshape(row[4], dim)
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
        unique = list(dict.fromkeys(clip_ids))
        found = {}
        conn = self._reader()
        for clip_id in unique:
            row = conn.execute(
                "SELECT n_frames, embeddings FROM clips WHERE clip_id = ?", (clip_id,)
            ).fetchone()
            if row is None:
                raise UnknownClip(f"no clip with id {clip_id!r}")
            found[clip_id] = np.frombuffer(row[1], dtype=np.float32).reshape(row[0], int(self.dim or 0))
        return [found[c] for c in clip_ids]

    def counts(self) -> dict[str, dict[str, int]]:
        """``{demonstrator: {task: clips}}`` over the stored rows (None read as "")."""
        rows = self._reader().execute(
            f"SELECT COALESCE({self._demonstrator_column}, ''), COALESCE(task, ''), COUNT(*) FROM clips "
            f"GROUP BY 1, 2 ORDER BY 1, 2"
        )
        out: dict[str, dict[str, int]] = {}
        for demo, task, n in rows:
            out.setdefault(demo, {})[task] = int(n)
        return out

    def clip_ids(self) -> list[str]:
        return [r[0] for r in self._reader().execute("SELECT clip_id FROM clips ORDER BY key")]

    def count_rows(self) -> int:
        """Rows in SQLite (equals ``len(self)`` unless a write is in flight)."""
        return int(self._reader().execute("SELECT COUNT(*) FROM clips").fetchone()[0])

    def disk_bytes(self) -> int:
        return sum(p.stat().st_size for p in self.directory.glob(DB_NAME + "*") if p.is_file())


class _EmptyIndex(ClipIndex):
    """Stands in until the first clip fixes the dimension: empty, and any search says so."""

    def __init__(self, frames_per_clip: int) -> None:
        super().__init__(dim=1, frames_per_clip=frames_per_clip, capacity=1)
        self.dim = None  # type: ignore[assignment]


def _rollback(conn: sqlite3.Connection) -> None:
    """Roll back the open transaction, if SQLite has not already (it has after SQLITE_FULL:
    a second ROLLBACK would fail with "no transaction is active")."""
    if conn.in_transaction:
        conn.execute("ROLLBACK")


def _label(i: int, total: int) -> str:
    return f"clip {i}: " if total > 1 else ""
