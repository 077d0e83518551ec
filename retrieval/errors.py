"""Errors a caller can cause; the service maps each to a 4xx status."""

from __future__ import annotations


class RetrievalError(Exception):
    """Base class: the message says what was wrong, in words a caller can act on."""


class InvalidEmbeddings(RetrievalError, ValueError):
    """An embedding sequence is empty, ragged, non-finite, has a zero row, or the wrong shape."""


class DimensionMismatch(InvalidEmbeddings):
    """The embeddings' width differs from the store's dimension."""


class InvalidRequest(RetrievalError, ValueError):
    """A parameter is out of range (segments, frames, metric, reg...)."""


class UnknownClip(RetrievalError, LookupError):
    """No clip has this id."""


class DuplicateClip(RetrievalError):
    """A clip with this id already exists."""


class EmptyStore(RetrievalError):
    """A query reached a store that holds no clips."""


class ReadOnlyStore(RetrievalError):
    """A write reached a store opened read-only."""


class StoreLocked(RetrievalError):
    """Another process (or another open store in this one) writes to this store directory."""


class WorkLimitExceeded(RetrievalError):
    """A query would cost more than the work budget its caller set (``retrieval.cancel``)."""
