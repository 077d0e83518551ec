"""A shared thread pool for chunked, GIL-free kernels.

Kernels release the GIL, so a plain thread pool gives real parallelism without a
native threading layer (which would be unsafe with several request threads calling
at once, and after fork). The worker count comes from ``RHYME_THREADS`` or the CPUs
this process may use.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

from retrieval.cancel import checkpoint, current_guard, guarded

T = TypeVar("T")

_pool: ThreadPoolExecutor | None = None
_pool_lock = threading.Lock()


def worker_count() -> int:
    env = os.environ.get("RHYME_THREADS")
    if env:
        return max(1, int(env))
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _get_pool() -> ThreadPoolExecutor:
    global _pool
    configure_native_threads()
    with _pool_lock:
        if _pool is None:
            _pool = ThreadPoolExecutor(max_workers=worker_count(), thread_name_prefix="rhyme-kernel")
        return _pool


_native_configured = False


def configure_native_threads() -> None:
    """Make FAISS and numpy's BLAS single-threaded, once per process (``RHYME_NATIVE_THREADS`` overrides).

    All our parallelism comes from the pool above; nested OpenMP/BLAS teams inside its
    tasks only add barrier stalls, which were 5-10x slowdowns here whenever another
    process kept the cores busy. torch's own thread pool is left alone.
    """
    global _native_configured
    if _native_configured:
        return
    _native_configured = True
    threads = int(os.environ.get("RHYME_NATIVE_THREADS", "1"))
    try:
        import faiss

        faiss.omp_set_num_threads(threads)
    except ImportError:  # pragma: no cover - faiss is a dependency
        pass
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=threads, user_api="blas")
    except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
        pass


def chunk_ranges(total: int, chunk: int) -> list[tuple[int, int]]:
    return [(start, min(start + chunk, total)) for start in range(0, total, chunk)]


def _cancellable(fn: Callable[..., T]) -> Callable[..., T]:
    """``fn`` preceded by a cancellation checkpoint, under the caller's guard in any thread."""
    guard = current_guard()
    if guard is None:
        return fn

    def task(*args: int) -> T:
        with guarded(guard):  # pool threads do not inherit the caller's context
            checkpoint()
            return fn(*args)

    return task


def run_chunks(fn: Callable[[int, int], T], total: int, chunk: int, min_parallel: int = 2) -> list[T]:
    """``[fn(start, stop) for each chunk]``, on the pool when there are several chunks.

    Each chunk starts with a ``retrieval.cancel`` checkpoint (the first ``Cancelled`` is raised here).
    """
    ranges = chunk_ranges(total, chunk)
    task = _cancellable(fn)
    if len(ranges) < min_parallel or worker_count() == 1:
        return [task(start, stop) for start, stop in ranges]
    pool = _get_pool()
    return list(pool.map(lambda r: task(*r), ranges))


def parallel_map(fn: Callable[[int], T], count: int) -> list[T]:
    """``[fn(i) for i in range(count)]`` on the pool (for GIL-free work such as FAISS searches),
    each call after a cancellation checkpoint."""
    task = _cancellable(fn)
    if count < 2 or worker_count() == 1:
        return [task(i) for i in range(count)]
    return list(_get_pool().map(task, range(count)))


def split_even(total: int, parts: int, minimum: int) -> Sequence[tuple[int, int]]:
    """At most ``parts`` contiguous ranges, none smaller than ``minimum`` unless there is one."""
    parts = max(1, min(parts, total // max(1, minimum)))
    step = -(-total // parts)
    return chunk_ranges(total, step)
