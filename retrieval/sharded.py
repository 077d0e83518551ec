"""Clips partitioned over shards, each searched on its own, the answers merged exactly.

A ``ShardedIndex`` stands where a ``ClipIndex`` does (in a ``ClipStore``, or bare) and
spreads the clips over ``N`` shards by their stable key (``key % N``). Each shard is an
``IndexShard``: a ``ClipIndex`` over its part with the same searches as a single index.
A query goes to every shard; each returns its own best clip per segment with its
distance, and the coordinator keeps, per segment, the smallest distance (ties to the
smaller key). That is the single-process answer: the certified search returns the
exhaustive top-1 of its shard, ordered by (distance, key) as everywhere, a pair's
distance does not depend on which other clips are scored with it, and the minimum over
shards of each shard's minimum is the minimum over all clips.

Backends:

* ``local``: shards are objects in this process, searched one after another (each
  search runs on the kernel pool). For tests and for reading a sharded layout.
* ``ray``: each shard is a Ray actor (``ray.remote(IndexShard)``), on this machine
  (a local Ray started on first use) or on a cluster (``RAY_ADDRESS``); shards search in
  parallel. Ray is an optional extra (``pip install 'rhyme[ray]'``).

Durability does not move: a ``ClipStore`` writes SQLite first and then the shards, as it
does with one index; at open it streams its rows to their shards. A search holds the
coordinator's read lock and writes its write lock, so each query sees one state.

Limits: the OT work budget (``retrieval.cancel``) applies per shard (each shard gets the
query's budget); a caller's stop check (a dropped client) is honoured between shards in
the local backend and not inside Ray shards, which finish their part.
"""

from __future__ import annotations

import os
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from retrieval.cancel import SearchGuard, checkpoint, current_guard, guarded
from retrieval.errors import WorkLimitExceeded
from retrieval.index import ClipIndex, ClipInfo
from retrieval.locks import ReadWriteLock
from retrieval.parallel import worker_count
from retrieval.search import Metric, SearchConfig, SegmentHit, search_index

Backend = Literal["local", "ray"]
BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class ShardHit:
    """A shard's best clip for one segment (no slot: slots are per shard)."""

    distance: float
    info: ClipInfo
    candidates_scored: int
    certified: bool
    unconverged: int


class IndexShard:
    """One part of the clips: a ``ClipIndex`` and its searches (a Ray actor in the ray backend)."""

    def __init__(
        self,
        dim: int,
        frames_per_clip: int,
        storage: str = "float32",
        directory: str | None = None,
        threads: int | None = None,
    ) -> None:
        if threads is not None:  # a Ray worker process: its own kernel pool size
            os.environ["RHYME_THREADS"] = str(threads)
        self.index = ClipIndex(
            dim, frames_per_clip, storage=storage, directory=Path(directory) if directory else None
        )

    def add(self, clips: np.ndarray, infos: Sequence[ClipInfo]) -> int:
        self.index.add(clips, infos)
        return len(self.index)

    def remove(self, keys: Sequence[int]) -> int:
        return self.index.remove(keys)

    def size(self) -> int:
        return len(self.index)

    def nbytes(self) -> int:
        return self.index.nbytes()

    def search(
        self,
        queries: np.ndarray,
        metric: Metric,
        exact: bool,
        config: SearchConfig,
        max_ot_work: int | None = None,
    ) -> list[ShardHit] | None:
        """This shard's best clip per segment; None if the shard is empty."""
        with self.index.lock.read():
            if len(self.index) == 0:
                return None
            if max_ot_work is None or current_guard() is not None:
                hits = search_index(self.index, queries, metric, exact, config)
            else:  # in a Ray worker: the caller's budget, applied here
                with guarded(SearchGuard(max_ot_work=max_ot_work)):
                    hits = search_index(self.index, queries, metric, exact, config)
            return [
                ShardHit(h.distance, self.index.info(h.slot), h.candidates_scored, h.certified, h.unconverged)
                for h in hits
            ]

    def embeddings_of(self, keys: Sequence[int]) -> list[np.ndarray]:
        """Resampled copies of clips by key (float32), for a bare sharded index."""
        with self.index.lock.read():
            slots = np.array([self.index.slot_of(k) for k in keys], dtype=np.int64)
            return list(self.index.clip_rows(slots))

    def close(self) -> None:
        self.index.close()


def merge_hits(per_shard: Sequence[Sequence[ShardHit] | None]) -> list[SegmentHit]:
    """Per segment, the best of the shards' hits by (distance, key); pairs scored are summed."""
    answered = [hits for hits in per_shard if hits is not None]
    if not answered:
        raise ValueError("no shard holds a clip")
    merged = []
    for segment in zip(*answered, strict=True):
        best = min(segment, key=lambda h: (h.distance, h.info.key))
        merged.append(
            SegmentHit(
                slot=-1,
                distance=best.distance,
                candidates_scored=sum(h.candidates_scored for h in segment),
                certified=all(h.certified for h in segment),
                unconverged=sum(h.unconverged for h in segment),
                info=best.info,
            )
        )
    return merged


class ShardedIndex:
    """``N`` shards behind the parts of the ``ClipIndex`` interface a store and a search use."""

    def __init__(
        self,
        dim: int,
        frames_per_clip: int = 30,
        shards: int = 2,
        backend: Backend = "local",
        storage: str = "float32",
        directory: Path | None = None,
        threads_per_shard: int | None = None,
    ) -> None:
        if shards < 1:
            raise ValueError(f"shards must be at least 1, got {shards}")
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; choose one of {list(BACKENDS)}")
        self.dim = int(dim)
        self.frames_per_clip = int(frames_per_clip)
        self.n_shards = int(shards)
        self.backend = backend
        self.lock = ReadWriteLock()
        self._size = 0
        dirs = [str(directory / f"shard-{i}") if directory is not None else None for i in range(shards)]
        if backend == "local":
            self._shards: list[Any] = [IndexShard(dim, frames_per_clip, storage, d) for d in dirs]
        else:
            # This machine's cores split over the shards (each actor's kernel pool), as Ray CPUs too.
            threads = threads_per_shard or max(1, worker_count() // shards)
            actor = _ray_actor_class().options(num_cpus=threads)
            self._shards = [actor.remote(dim, frames_per_clip, storage, d, threads) for d in dirs]
            _ray_get([s.size.remote() for s in self._shards])  # fail here if an actor cannot start

    # -- calls on every shard ------------------------------------------------------------

    def _call(self, method: str, per_shard_args: Sequence[tuple] | None = None) -> list[Any]:
        args = per_shard_args or [()] * self.n_shards
        if self.backend == "local":
            out = []
            for shard, a in zip(self._shards, args, strict=True):
                checkpoint()
                out.append(getattr(shard, method)(*a))
            return out
        return _ray_get([getattr(s, method).remote(*a) for s, a in zip(self._shards, args, strict=True)])

    def shard_of(self, key: int) -> int:
        return int(key) % self.n_shards

    # -- writes ---------------------------------------------------------------------------

    def reserve(self, capacity: int) -> None:
        """Shards grow on their own; nothing to do up front."""

    def add(self, clips: np.ndarray | Sequence[np.ndarray], infos: Sequence[ClipInfo]) -> None:
        if len(clips) != len(infos):
            raise ValueError(f"{len(clips)} clips but {len(infos)} ClipInfo records")
        if not infos:
            return
        parts: dict[int, list[int]] = defaultdict(list)
        for i, info in enumerate(infos):
            parts[self.shard_of(info.key)].append(i)
        with self.lock.write():
            targets = sorted(parts)
            batches = []
            for shard in targets:
                rows = parts[shard]
                batch = clips[rows] if isinstance(clips, np.ndarray) else [clips[i] for i in rows]
                batches.append((batch, [infos[i] for i in rows]))
            if self.backend == "local":
                for shard, (batch, part) in zip(targets, batches, strict=True):
                    self._shards[shard].add(batch, part)
            else:
                _ray_get(
                    [self._shards[s].add.remote(b, p) for s, (b, p) in zip(targets, batches, strict=True)]
                )
            self._size += len(infos)

    def remove(self, keys: Sequence[int]) -> int:
        with self.lock.write():
            return self.remove_locked(keys)

    def remove_locked(self, keys: Sequence[int]) -> int:
        parts: dict[int, list[int]] = defaultdict(list)
        for key in keys:
            parts[self.shard_of(key)].append(int(key))
        removed = 0
        for shard, part in parts.items():
            shard_obj = self._shards[shard]
            removed += (
                shard_obj.remove(part) if self.backend == "local" else _ray_get(shard_obj.remove.remote(part))
            )
        self._size -= removed
        return removed

    # -- reads (hold lock.read()) -----------------------------------------------------------

    def __len__(self) -> int:
        return self._size

    def search(
        self, queries: np.ndarray, metric: Metric, exact: bool, config: SearchConfig
    ) -> list[SegmentHit]:
        """The best clip per segment over all shards (``merge_hits``)."""
        guard = current_guard()
        budget = guard.max_ot_work if guard is not None else None
        # A local shard runs under the caller's guard already; a Ray shard applies the budget itself.
        per_shard = self._call("search", [(queries, metric, exact, config, budget)] * self.n_shards)
        return merge_hits(per_shard)

    def embeddings_of(self, infos: Sequence[ClipInfo]) -> list[np.ndarray]:
        out = []
        for info in infos:
            shard = self._shards[self.shard_of(info.key)]
            got = (
                shard.embeddings_of([info.key])
                if self.backend == "local"
                else _ray_get(shard.embeddings_of.remote([info.key]))
            )
            out.append(got[0])
        return out

    def shard_sizes(self) -> list[int]:
        return self._call("size")

    def nbytes(self) -> int:
        return int(sum(self._call("nbytes")))

    def close(self) -> None:
        if self.backend == "local":
            for shard in self._shards:
                shard.close()
            return
        import ray

        for shard in self._shards:
            ray.kill(shard)
        self._shards = []


def _ray_actor_class() -> Any:
    """``ray.remote(IndexShard)``, starting a local Ray (or joining ``RAY_ADDRESS``) if none is up."""
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError(
            "the ray backend needs Ray: pip install 'rhyme[ray]' (or pip install ray)"
        ) from exc
    if not ray.is_initialized():
        address = os.environ.get("RAY_ADDRESS")
        ray.init(
            address=address,
            include_dashboard=False,
            log_to_driver=False,
            ignore_reinit_error=True,
            configure_logging=False,
            # Ray runs workers at nice 15 by default: a shard is the serving path, not background
            # work (measured: 250 ms instead of 13 ms per shard search beside a busy process).
            _system_config=None if address else {"worker_niceness": 0},
        )
    return ray.remote(num_cpus=1)(IndexShard)


def _ray_get(refs: Any) -> Any:
    """``ray.get``, with a shard's budget refusal raised here as the same error a single index raises."""
    import ray

    try:
        return ray.get(refs)
    except ray.exceptions.RayTaskError as exc:
        cause = getattr(exc, "cause", None)
        if isinstance(cause, WorkLimitExceeded):
            raise cause from None
        raise


__all__ = ["BACKENDS", "IndexShard", "ShardHit", "ShardedIndex", "merge_hits"]
