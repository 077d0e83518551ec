"""Building a store's search index from its SQLite rows (a cache: rebuilt at every open).

The index holds every clip's scored copy (``frames_per_clip`` x ``dim`` float32, or float16
with ``storage="float16"``) in RAM, or in a file read with pread (``directory``) so a store
can outgrow RAM; with ``shards > 1`` or ``backend="ray"`` it is a ``ShardedIndex``
(``retrieval.sharded``). SQLite stays the one durable copy either way.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np

from retrieval import store_sql as sql
from retrieval.index import ClipIndex, ClipInfo
from retrieval.sharded import ShardedIndex

LOAD_BATCH = 2048  # rows read from SQLite at a time


def new_index(
    dim: int,
    frames_per_clip: int,
    storage: str,
    directory: Path | None,
    shards: int = 1,
    backend: str = "local",
) -> ClipIndex | ShardedIndex:
    """An empty index for ``dim``-d clips (``directory``: keep the clips in a file there)."""
    if shards > 1 or backend != "local":
        return ShardedIndex(
            dim,
            frames_per_clip,
            shards=shards,
            backend=backend,  # type: ignore[arg-type]
            storage=storage,
            directory=directory,
        )
    return ClipIndex(dim, frames_per_clip, storage=storage, directory=directory)


def load_rows(
    index: ClipIndex | ShardedIndex,
    conn: sqlite3.Connection,
    demonstrator_column: str,
    frames_per_clip: int,
    dim: int,
    label: str = "",
    progress: bool = False,
) -> None:
    """Add every row of the store file to ``index``, in key order, ``LOAD_BATCH`` at a time."""
    from tqdm import tqdm

    count = sql.count(conn)
    index.reserve(max(count, 1))
    with tqdm(total=count, desc=f"loading {label}", unit="clip", disable=not progress) as bar:
        for rows in sql.scored_batches(conn, demonstrator_column, LOAD_BATCH):
            blob = b"".join(r[5] for r in rows)
            arr = np.frombuffer(blob, dtype=np.float32).reshape(len(rows), frames_per_clip, dim)
            infos = [
                ClipInfo(key=r[0], clip_id=r[1], task=r[2], demonstrator=r[3], n_frames=r[4]) for r in rows
            ]
            index.add(arr, infos)
            bar.update(len(rows))


class EmptyIndex(ClipIndex):
    """Stands in until the first clip fixes the dimension: empty, and any search says so."""

    def __init__(self, frames_per_clip: int) -> None:
        super().__init__(dim=1, frames_per_clip=frames_per_clip, capacity=1)
        self.dim = None  # type: ignore[assignment]
