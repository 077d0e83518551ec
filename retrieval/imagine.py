"""Imagine-Demo: compose a demonstrator video for a robot episode from play clips.

The robot's embedding sequence ``[T, D]`` is cut into ``segments`` contiguous
chunks (remainder to the last), each chunk is resampled to ``frames_per_segment``
evenly spaced frames (``retrieval.resample``), and for each chunk the clip with the
smallest distance (OT or TCC) is retrieved. The imagined demo is the concatenation
of the retrieved clips' embeddings, in segment order.

Modes: ``metric="ot", exact=True`` is certified pruning (equal to the exhaustive
top-1, see ``retrieval.search``); ``exact=False`` scores a fixed number of
nearest-centroid candidates and reports per segment whether its answer is
certified anyway; ``metric="tcc"`` scans every clip when exact and the nearest
centroids otherwise (no certificate exists for TCC).

This is the one code path used by the trainer (in-process), ``POST /imagine`` and
``rhyme imagine``.
"""

from __future__ import annotations

import random
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from retrieval.embeddings import as_embedding_sequence
from retrieval.errors import EmptyStore, InvalidRequest, WorkLimitExceeded
from retrieval.index import ClipIndex
from retrieval.resample import resample_frames, segment_bounds
from retrieval.search import Metric, SearchConfig, SegmentHit, search_index
from retrieval.sharded import ShardedIndex

if TYPE_CHECKING:
    from retrieval.store import ClipStore

MAX_SEGMENTS = 256
MAX_FRAMES_PER_SEGMENT = 1024


@dataclass(frozen=True)
class SegmentMatch:
    """The clip retrieved for one chunk of the query."""

    start: int  # first query frame of the chunk
    end: int  # one past its last frame
    clip_id: str
    distance: float
    candidates_scored: int
    certified: bool  # provably equal to the exhaustive top-1 under this metric
    task: str | None
    demonstrator: str | None  # who recorded the clip, e.g. "sphere-easy"
    clip_frames: int  # frames of the clip as stored (its share of ``ImagineResult.embeddings``)

    @property
    def embodiment(self) -> str | None:
        """Deprecated name of ``demonstrator``."""
        return self.demonstrator


@dataclass(frozen=True)
class ImagineResult:
    segments: list[SegmentMatch]
    metric: str
    exact: bool
    reg: float  # Sinkhorn regularisation the OT distances were computed with
    frames_per_segment: int
    timings_ms: dict[str, float]
    embeddings: np.ndarray | None = None  # concatenated clip embeddings [sum clip_frames, D]
    unconverged_pairs: int = 0
    recall_estimate: float | None = None  # approximate mode: audited share of exact answers

    @property
    def clip_ids(self) -> list[str]:
        return [s.clip_id for s in self.segments]

    @property
    def candidates_scored(self) -> int:
        return sum(s.candidates_scored for s in self.segments)

    def to_dict(self, include_embeddings: bool = False) -> dict[str, Any]:
        out: dict[str, Any] = {
            "segments": [vars(s).copy() for s in self.segments],
            "reg": self.reg,
            "metric": self.metric,
            "exact": self.exact,
            "frames_per_segment": self.frames_per_segment,
            "timings_ms": dict(self.timings_ms),
            "unconverged_pairs": self.unconverged_pairs,
            "recall_estimate": self.recall_estimate,
        }
        if include_embeddings and self.embeddings is not None:
            out["embeddings"] = self.embeddings.tolist()
        return out


class RecallMonitor:
    """Audits a random share of approximate answers against the certified search.

    ``recall`` is the share of audited segments whose approximate answer equalled the
    exact one (top-1 recall). Thread-safe.
    """

    def __init__(self, audit_rate: float = 0.0, seed: int | None = None) -> None:
        self.audit_rate = float(audit_rate)
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self.audited = 0
        self.agreed = 0

    def should_audit(self) -> bool:
        if self.audit_rate <= 0:
            return False
        with self._lock:
            return self._rng.random() < self.audit_rate

    def record(self, agreed: int, total: int) -> None:
        with self._lock:
            self.agreed += agreed
            self.audited += total

    @property
    def recall(self) -> float | None:
        with self._lock:
            return self.agreed / self.audited if self.audited else None


Index = ClipIndex | ShardedIndex


def _index_of(source: ClipStore | Index) -> Index:
    return source if isinstance(source, ClipIndex | ShardedIndex) else source.index


def _search(
    index: Index, queries: np.ndarray, metric: Metric, exact: bool, config: SearchConfig
) -> list[SegmentHit]:
    if isinstance(index, ShardedIndex):
        return index.search(queries, metric, exact, config)
    return search_index(index, queries, metric, exact, config)


def _hit_key(index: Index, hit: SegmentHit) -> int:
    return hit.info.key if hit.info is not None else index.info(hit.slot).key


def prepare_query(
    embeddings: Any, dim: int, segments: int, frames_per_segment: int
) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Checked, normalised query chunks resampled to ``[segments, frames_per_segment, D]``, and their bounds."""
    if not (1 <= segments <= MAX_SEGMENTS):
        raise InvalidRequest(f"segments must be between 1 and {MAX_SEGMENTS}, got {segments}")
    if not (1 <= frames_per_segment <= MAX_FRAMES_PER_SEGMENT):
        raise InvalidRequest(
            f"frames_per_segment must be between 1 and {MAX_FRAMES_PER_SEGMENT}, got {frames_per_segment}"
        )
    query = as_embedding_sequence(embeddings, dim=dim)
    if len(query) < segments:
        raise InvalidRequest(
            f"embeddings have {len(query)} frames, fewer than the {segments} segments asked for"
        )
    bounds = segment_bounds(len(query), segments)
    chunks = np.stack([resample_frames(query[a:b], frames_per_segment) for a, b in bounds])
    return chunks, bounds


def imagine_demo(
    source: ClipStore | Index,
    embeddings: Any,
    segments: int = 4,
    frames_per_segment: int = 30,
    metric: Metric = "ot",
    exact: bool = True,
    include_embeddings: bool = False,
    config: SearchConfig | None = None,
    recall_monitor: RecallMonitor | None = None,
    **overrides: Any,
) -> ImagineResult:
    """Retrieve the best clip for each chunk of ``embeddings [T, D]`` and compose them.

    ``source`` is a ``ClipStore`` (durable) or a bare ``ClipIndex`` / ``ShardedIndex``. ``overrides`` replace
    fields of ``config`` (e.g. ``reg=0.1``, ``approx_candidates=128``). With
    ``include_embeddings`` the result carries the concatenated clip embeddings: the
    stored full sequences for a store, the resampled copies for a bare index.
    """
    started = time.perf_counter()
    if metric not in ("ot", "tcc"):
        raise InvalidRequest(f"metric must be 'ot' or 'tcc', got {metric!r}")
    try:
        config = (config or SearchConfig()).with_overrides(**overrides)
    except (TypeError, ValueError) as exc:
        raise InvalidRequest(str(exc)) from exc
    index = _index_of(source)
    queries, bounds = prepare_query(embeddings, index.dim, segments, frames_per_segment)
    prepared = time.perf_counter()
    with index.lock.read():
        if len(index) == 0:
            raise EmptyStore("the store holds no clips yet; add clips with POST /clips first")
        hits = _search(index, queries, metric, exact, config)
        searched = time.perf_counter()
        recall = None
        if recall_monitor is not None and metric == "ot" and not exact:
            if recall_monitor.should_audit():
                try:
                    truth = _search(index, queries, "ot", True, config)
                except WorkLimitExceeded:  # the audit is the service's cost, never the caller's error
                    truth = None
                if truth is not None:
                    recall_monitor.record(
                        sum(
                            _hit_key(index, h) == _hit_key(index, t) for h, t in zip(hits, truth, strict=True)
                        ),
                        len(hits),
                    )
            recall = recall_monitor.recall
        infos = [h.info if h.info is not None else index.info(h.slot) for h in hits]
        clip_embeddings = None
        if include_embeddings:
            if isinstance(source, ShardedIndex):
                clip_embeddings = np.concatenate(source.embeddings_of(infos))
            elif isinstance(source, ClipIndex):
                clip_embeddings = index.clip_rows(np.array([h.slot for h in hits])).reshape(-1, index.dim)
            else:
                clip_embeddings = np.concatenate(source.fetch_embeddings([i.clip_id for i in infos]))
    matches = [
        SegmentMatch(
            start=a,
            end=b,
            clip_id=info.clip_id,
            distance=hit.distance,
            candidates_scored=hit.candidates_scored,
            certified=hit.certified,
            task=info.task,
            demonstrator=info.demonstrator,
            clip_frames=index.frames_per_clip
            if isinstance(source, ClipIndex | ShardedIndex)
            else info.n_frames,
        )
        for (a, b), hit, info in zip(bounds, hits, infos, strict=True)
    ]
    done = time.perf_counter()
    return ImagineResult(
        segments=matches,
        metric=metric,
        exact=exact,
        reg=config.reg,
        frames_per_segment=frames_per_segment,
        timings_ms={
            "prepare": 1e3 * (prepared - started),
            "search": 1e3 * (searched - prepared),
            "total": 1e3 * (done - started),
        },
        embeddings=clip_embeddings,
        unconverged_pairs=sum(h.unconverged for h in hits),
        recall_estimate=recall,
    )


def imagine_episodes(
    source: ClipStore | Index,
    episodes: Mapping[str, Any],
    progress: bool = True,
    **kwargs: Any,
) -> Iterator[tuple[str, ImagineResult]]:
    """``imagine_demo`` for every episode of a dataset, in key order, with a progress bar."""
    from tqdm import tqdm

    for name in tqdm(sorted(episodes), desc="imagine", unit="episode", disable=not progress):
        yield name, imagine_demo(source, episodes[name], **kwargs)
