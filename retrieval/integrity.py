"""A damaged store checked, salvaged, and a live store copied: ``rhyme store check / recover /
backup``.

``check_store`` reads the SQLite file read-only and reports three layers of damage:

* the file: ``PRAGMA integrity_check`` (every page and index of the database);
* the rows: each clip's ``embeddings`` blob must hold ``n_frames x dim`` finite float32 with
  unit rows, its ``resampled`` copy (what the search index holds) ``frames_per_clip x dim``,
  its ``centroid`` the mean of that copy (what the FAISS prune is built from), its ``meta``
  JSON;
* the index cache: an ``index_on_disk`` store's ``DIR/index`` files are rebuilt from the
  table at every open, so they are reported as stale, never trusted.

``recover_store`` copies every clip it can read and that passes the row checks into a new
store (ids, tasks, demonstrators and meta kept) and counts the rest as lost, reading row by
row so that one unreadable page costs only the rows on it. ``backup_store`` takes a
consistent copy of a store that a service is writing to, through SQLite's online backup API
(one step: a snapshot at the moment it starts, WAL readers never block the writer), into a
temporary name that is renamed into place only once complete and fsynced: a killed backup
leaves the live store untouched and no half-copy that looks like a store.
"""

from __future__ import annotations

import json
import os
import sqlite3
from collections.abc import Iterator
from contextlib import closing  # sqlite3's own context manager commits, it does not close
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from retrieval.store import DB_NAME, DEFAULT_FRAMES_PER_CLIP, INDEX_DIR, ClipStore, NewClip

UNIT_TOL = 1e-3  # |norm - 1| of a stored row (float32 written from unit rows)
CENTROID_TOL = 1e-4


class StoreDamaged(RuntimeError):
    """A store file SQLite cannot open or that fails its integrity check."""


@dataclass
class StoreReport:
    """What ``check_store`` found; ``ok`` when nothing is damaged."""

    directory: str
    clips: int = 0
    readable_rows: int = 0
    file_errors: list[str] = field(default_factory=list)
    bad_rows: dict[str, str] = field(default_factory=dict)  # clip id (or key) -> what is wrong
    unreadable_keys: list[int] = field(default_factory=list)
    stale_index_files: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not (self.file_errors or self.bad_rows or self.unreadable_keys)

    def to_dict(self) -> dict:
        return {**asdict(self), "ok": self.ok}


def open_read_only(directory: str | Path) -> sqlite3.Connection:
    """The store's SQLite file, read-only (a missing file is an error, never created)."""
    path = Path(directory) / DB_NAME
    if not path.is_file():
        raise FileNotFoundError(f"no clip store at {directory} ({DB_NAME} missing)")
    return sqlite3.connect(f"file:{path}?mode=ro", uri=True)


def quick_check(directory: str | Path) -> str | None:
    """None if the store's file passes ``PRAGMA quick_check``, else the first problem."""
    try:
        with closing(open_read_only(directory)) as conn:
            result = conn.execute("PRAGMA quick_check(1)").fetchone()[0]
    except sqlite3.DatabaseError as exc:
        return _one_line(str(exc))
    return None if result == "ok" else _one_line(str(result))


def _one_line(text: str) -> str:
    return " ".join(text.replace("*** in database main ***", "").split())


def damaged_store_message(directory: str | Path, problem: str) -> str:
    """The one line ``rhyme serve`` prints for a damaged store, with the way back."""
    return (
        f"the clip store {Path(directory) / DB_NAME} is damaged ({problem}); see what is readable with "
        f"`rhyme store check {directory}`, then salvage it with `rhyme store recover {directory} --out NEW` "
        f"and serve NEW, or serve a copy taken earlier with `rhyme store backup`"
    )


def check_store(directory: str | Path) -> StoreReport:
    """The damage a store holds (module docstring); raises ``StoreDamaged`` only when the file
    cannot be opened as a database at all."""
    directory = Path(directory)
    report = StoreReport(str(directory))
    try:
        conn = open_read_only(directory)
        conn.execute("SELECT 1 FROM sqlite_master").fetchall()
    except sqlite3.DatabaseError as exc:
        raise StoreDamaged(damaged_store_message(directory, str(exc))) from exc
    with closing(conn):
        try:
            problems = [r[0] for r in conn.execute("PRAGMA integrity_check(100)").fetchall()]
        except sqlite3.DatabaseError as exc:
            problems = [str(exc)]
        report.file_errors = [p for p in problems if p != "ok"]
        dim, frames = _store_shape(conn)
        for key, row, error in _rows(conn):
            report.clips += 1
            if error is not None:
                report.unreadable_keys.append(key)
                continue
            report.readable_rows += 1
            why = row_problem(row, dim, frames)
            if why is not None:
                report.bad_rows[str(row[1])] = why
    index_dir = directory / INDEX_DIR
    if index_dir.is_dir():
        report.stale_index_files = sorted(p.name for p in index_dir.iterdir())
    return report


def row_problem(row: tuple, dim: int | None, frames: int) -> str | None:
    """What is wrong with one ``clips`` row ``(key, clip_id, task, demonstrator, meta, n_frames,
    embeddings, resampled, centroid)``, or None."""
    _, clip_id, _, _, meta, n_frames, emb, resampled, centroid = row
    if dim is None:
        return "the store records no dimension"
    if not isinstance(clip_id, str) or not clip_id:
        return "no clip id"
    try:
        json.loads(meta)
    except (TypeError, ValueError):
        return "meta is not JSON"
    if not isinstance(emb, bytes) or len(emb) != int(n_frames) * dim * 4:
        return f"embeddings blob of {len(emb) if isinstance(emb, bytes) else 0} bytes, not {n_frames} x {dim} float32"
    z = np.frombuffer(emb, dtype=np.float32).reshape(int(n_frames), dim)
    if not np.isfinite(z).all():
        return "non-finite embeddings"
    if np.abs(np.linalg.norm(z, axis=1) - 1).max() > UNIT_TOL:
        return "embedding rows are not unit length"
    scored = z
    if resampled is not None:
        if len(resampled) != frames * dim * 4:
            return f"resampled blob of {len(resampled)} bytes, not {frames} x {dim} float32"
        scored = np.frombuffer(resampled, dtype=np.float32).reshape(frames, dim)
    if not isinstance(centroid, bytes) or len(centroid) != dim * 4:
        return "centroid blob of the wrong size"
    mean = scored.mean(axis=0, dtype=np.float64)
    if not np.allclose(np.frombuffer(centroid, dtype=np.float32), mean, atol=CENTROID_TOL):
        return "centroid disagrees with the clip's frames"
    return None


_COLUMNS = "key, clip_id, task, {demo}, meta, n_frames, embeddings, resampled, centroid"


def _rows(conn: sqlite3.Connection) -> Iterator[tuple[int, tuple | None, str | None]]:
    """``(key, row, error)`` for every key the table may hold, one SELECT each, so a damaged
    page loses its own rows only. Keys come from the table's key range (the ``sqlite_sequence``
    high-water mark when the range itself cannot be read)."""
    demo = "embodiment" if "embodiment" in _columns(conn) else "demonstrator"
    query = f"SELECT {_COLUMNS.format(demo=demo)} FROM clips WHERE key = ?"
    try:
        keys = [r[0] for r in conn.execute("SELECT key FROM clips ORDER BY key")]
    except sqlite3.DatabaseError:
        keys = list(range(1, _high_water(conn) + 1))
    for key in keys:
        try:
            row = conn.execute(query, (key,)).fetchone()
        except sqlite3.DatabaseError as exc:
            yield key, None, str(exc)
            continue
        if row is not None:
            yield key, row, None


def _high_water(conn: sqlite3.Connection) -> int:
    for query in ("SELECT seq FROM sqlite_sequence WHERE name = 'clips'", "SELECT MAX(key) FROM clips"):
        try:
            value = conn.execute(query).fetchone()
        except sqlite3.DatabaseError:
            continue
        if value and value[0]:
            return int(value[0])
    return 0


def _columns(conn: sqlite3.Connection) -> set[str]:
    try:
        return {r[1] for r in conn.execute("PRAGMA table_info(clips)")}
    except sqlite3.DatabaseError:
        return set()


def _store_shape(conn: sqlite3.Connection) -> tuple[int | None, int]:
    try:
        meta = dict(conn.execute("SELECT key, value FROM store_meta").fetchall())
    except sqlite3.DatabaseError:
        meta = {}
    dim = int(meta["dim"]) if "dim" in meta else None
    return dim, int(meta.get("frames_per_clip", DEFAULT_FRAMES_PER_CLIP))


def recover_store(directory: str | Path, out: str | Path, batch: int = 512) -> dict:
    """Every readable, sound clip of ``directory`` into a new store at ``out``:
    ``{"recovered", "lost", "lost_clips", "out"}`` (``lost_clips``: id or key -> why)."""
    directory, out = Path(directory), Path(out)
    if (out / DB_NAME).exists():
        raise FileExistsError(f"{out} already holds a store; recover into a new folder")
    with closing(open_read_only(directory)) as conn:
        dim, frames = _store_shape(conn)
        if dim is None:
            raise StoreDamaged(f"{directory}: the store's dimension cannot be read; nothing to recover")
        lost: dict[str, str] = {}
        recovered = 0
        with ClipStore(out, dim=dim, frames_per_clip=frames) as new:
            pending: list[NewClip] = []
            for key, row, error in _rows(conn):
                if row is None:
                    lost[f"key {key}"] = f"unreadable: {error}"
                    continue
                why = row_problem(row, dim, frames)
                if why is not None:
                    lost[str(row[1] or f"key {key}")] = why
                    continue
                _, clip_id, task, demo, meta, n_frames, emb, _, _ = row
                z = np.frombuffer(emb, dtype=np.float32).reshape(int(n_frames), dim)
                pending.append(NewClip(z.copy(), clip_id, task, demo, json.loads(meta)))
                if len(pending) >= batch:
                    recovered += len(new.add_many(pending))
                    pending = []
            if pending:
                recovered += len(new.add_many(pending))
    return {"recovered": recovered, "lost": len(lost), "lost_clips": lost, "out": str(out)}


def backup_store(directory: str | Path, out: str | Path) -> dict:
    """A consistent copy of a (possibly live) store at ``out``: ``{"clips", "bytes", "out"}``."""
    directory, out = Path(directory), Path(out)
    if (out / DB_NAME).exists():
        raise FileExistsError(f"{out} already holds a store; back up into a new folder")
    out.mkdir(parents=True, exist_ok=True)
    final, partial = out / DB_NAME, out / f".{DB_NAME}.partial"
    partial.unlink(missing_ok=True)
    with closing(open_read_only(directory)) as src, closing(sqlite3.connect(partial)) as dst:
        src.backup(dst)  # pages=-1: one step, one read snapshot of the source
        dst.execute("PRAGMA journal_mode=DELETE")  # a self-contained file: no -wal beside it
        clips = dst.execute("SELECT COUNT(*) FROM clips").fetchone()[0]
        problem = dst.execute("PRAGMA quick_check(1)").fetchone()[0]
    if problem != "ok":
        partial.unlink(missing_ok=True)
        raise StoreDamaged(f"the copy of {directory} fails its check ({problem}); the source may be damaged")
    with open(partial, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(partial, final)  # only a complete, checked copy ever carries the store's name
    dir_fd = os.open(out, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
    return {"clips": int(clips), "bytes": final.stat().st_size, "out": str(out)}
