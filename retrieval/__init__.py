"""Retrieval: sequence distances, the play-clip store and Imagine-Demo.

Public API (imported lazily, so ``rhyme --help`` stays fast)::

    from retrieval import ClipStore, NewClip, ClipIndex, SearchConfig, imagine_demo

    store = ClipStore("stores/play", dim=256)          # SQLite (WAL, synchronous=FULL) + FAISS
    store.add(embeddings, task="kettle")               # [T, D], rows normalised on insert
    result = imagine_demo(store, robot_embeddings,     # [T, D]
                          segments=4, frames_per_segment=30, metric="ot", exact=True,
                          include_embeddings=True)
    result.segments[0].clip_id, result.segments[0].distance, result.embeddings

Distances live in ``retrieval.distances`` (``sinkhorn_distances``, ``tcc_distances``,
bounds, POT references).
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_EXPORTS = {
    "ClipStore": "retrieval.store",
    "NewClip": "retrieval.store",
    "ClipRecord": "retrieval.store",
    "ClipIndex": "retrieval.index",
    "ClipInfo": "retrieval.index",
    "SearchConfig": "retrieval.search",
    "imagine_demo": "retrieval.imagine",
    "imagine_episodes": "retrieval.imagine",
    "ImagineResult": "retrieval.imagine",
    "SegmentMatch": "retrieval.imagine",
    "RecallMonitor": "retrieval.imagine",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'retrieval' has no attribute {name!r}")
