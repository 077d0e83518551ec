"""Cooperative cancellation of a running search, for callers that may stop waiting.

A search runs in worker threads that cannot be interrupted from outside, so it checks
instead: the caller installs a stop check for its context (``stop_when``), and the long
loops call ``checkpoint()`` between units of work (a block of clips, a round of a
certified search, one segment), which raises ``Cancelled`` once the check is true.
``retrieval.parallel`` carries the check into its pool threads. Without a check
installed, ``checkpoint()`` costs one context-variable read.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar

_stop: ContextVar[Callable[[], bool] | None] = ContextVar("rhyme_stop_check", default=None)


class Cancelled(Exception):
    """The caller's stop check became true: the work was abandoned part way."""


@contextmanager
def stop_when(check: Callable[[], bool]) -> Iterator[None]:
    """Within this block (this thread, and pool tasks it starts), ``checkpoint()`` honours ``check``."""
    token = _stop.set(check)
    try:
        yield
    finally:
        _stop.reset(token)


def checkpoint() -> None:
    """Raise ``Cancelled`` if the current context's stop check says so."""
    check = _stop.get()
    if check is not None and check():
        raise Cancelled("stopped: the caller no longer waits for this result")


def current_check() -> Callable[[], bool] | None:
    return _stop.get()
