"""Stopping a running search: the caller's stop check and a work budget.

A search runs in worker threads that cannot be interrupted from outside, so it checks
instead. The caller installs a ``SearchGuard`` for its context (``guarded``); the long
loops call ``checkpoint()`` between units of work (a block of clips, a round of a
certified search, one segment), which raises ``Cancelled`` once the stop check is true,
and every Sinkhorn batch calls ``charge_ot_work`` first, which raises
``WorkLimitExceeded`` once the query's cost-matrix entries would pass the budget.

Why a budget: a certified search is cheap when a segment lies near some clips (the
bounds rule out the rest) and close to exhaustive when it lies far from all of them, e.g.
random embeddings. The budget is counted in cost-matrix entries (pairs x query frames x
clip frames), so a query is refused or not by what it is, not by how busy the machine is.

``retrieval.parallel`` carries the guard into its pool threads. Without one installed,
both calls cost a context-variable read.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field

from retrieval.errors import WorkLimitExceeded


class Cancelled(Exception):
    """The caller's stop check became true: the work was abandoned part way."""


@dataclass
class SearchGuard:
    stop: Callable[[], bool] | None = None
    max_ot_work: int | None = None  # cost-matrix entries of Sinkhorn problems, summed over the query
    ot_work: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)


_guard: ContextVar[SearchGuard | None] = ContextVar("rhyme_search_guard", default=None)


@contextmanager
def guarded(guard: SearchGuard) -> Iterator[SearchGuard]:
    """Within this block (this thread, and pool tasks it starts) the guard applies."""
    token = _guard.set(guard)
    try:
        yield guard
    finally:
        _guard.reset(token)


@contextmanager
def stop_when(check: Callable[[], bool]) -> Iterator[SearchGuard]:
    """``guarded`` with a stop check only."""
    with guarded(SearchGuard(stop=check)) as guard:
        yield guard


def current_guard() -> SearchGuard | None:
    return _guard.get()


def checkpoint() -> None:
    """Raise ``Cancelled`` if the current guard's stop check says so."""
    guard = _guard.get()
    if guard is not None and guard.stop is not None and guard.stop():
        raise Cancelled("stopped: the caller no longer waits for this result")


def charge_ot_work(entries: int) -> None:
    """Count ``entries`` cost-matrix entries (against the budget, if any) before they are solved."""
    guard = _guard.get()
    if guard is None:
        return
    with guard._lock:
        guard.ot_work += int(entries)
        used = guard.ot_work
    if guard.max_ot_work is not None and used > guard.max_ot_work:
        raise WorkLimitExceeded(
            f"this query needs more than {guard.max_ot_work:,} OT cost-matrix entries (the search "
            "budget): its segments lie far from every clip, so few clips can be ruled out. Use "
            "exact=false, fewer segments or frames, or raise the budget (RHYME_MAX_OT_WORK)"
        )
