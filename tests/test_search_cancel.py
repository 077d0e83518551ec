"""Cooperative cancellation: a stop check installed by the caller ends a search part way,
in every search mode and in the pool's threads, and costs nothing when absent."""

from __future__ import annotations

import threading

import pytest
from retrieval_fixtures import small_clips, small_episodes

from retrieval.cancel import Cancelled, SearchGuard, checkpoint, guarded, stop_when
from retrieval.errors import WorkLimitExceeded
from retrieval.imagine import imagine_demo
from retrieval.index import ClipIndex
from retrieval.parallel import run_chunks
from retrieval.search import SearchConfig


@pytest.fixture(scope="module")
def world_index():
    world, clips, tasks = small_clips(n=600, dim=16)
    return ClipIndex.from_arrays(clips, tasks=tasks), small_episodes(world, n=1)[0]


@pytest.mark.parametrize(("metric", "exact"), [("ot", True), ("ot", False), ("tcc", True), ("tcc", False)])
def test_a_stop_check_ends_every_kind_of_search(world_index, metric: str, exact: bool) -> None:
    index, episode = world_index
    config = SearchConfig(scan_block=64)  # several blocks, so a scan has checkpoints between them
    calls = {"n": 0}

    def stop_after_two() -> bool:  # the caller leaves once the search is under way
        calls["n"] += 1
        return calls["n"] > 2

    with stop_when(stop_after_two), pytest.raises(Cancelled):
        imagine_demo(index, episode, segments=4, metric=metric, exact=exact, config=config)
    with stop_when(lambda: False):  # a caller that waits gets the same answer as one without a check
        waited = imagine_demo(index, episode, segments=4, metric=metric, exact=exact, config=config)
    plain = imagine_demo(index, episode, segments=4, metric=metric, exact=exact, config=config)
    assert waited.clip_ids == plain.clip_ids


def test_the_check_reaches_pool_threads_and_is_scoped_to_its_block() -> None:
    gone = threading.Event()
    ran: list[int] = []

    def chunk(start: int, stop: int) -> int:
        ran.append(start)
        if start == 0:
            gone.set()  # the client leaves while the first chunks run
        return stop - start

    with stop_when(gone.is_set), pytest.raises(Cancelled):
        run_chunks(chunk, 64 * 10, 64)
    assert len(ran) < 10  # later chunks were not run
    checkpoint()  # outside the block there is no check
    assert sum(run_chunks(lambda a, b: b - a, 100, 10)) == 100


def test_the_work_budget_counts_cost_entries_and_refuses_past_it(world_index) -> None:
    index, episode = world_index
    guard = SearchGuard(max_ot_work=10**12)
    with guarded(guard):  # approximate: exactly segments x candidates x frames x clip frames
        imagine_demo(index, episode, segments=4, frames_per_segment=20, exact=False, approx_candidates=16)
    assert guard.ot_work == 4 * 16 * 20 * index.frames_per_clip
    with (
        guarded(SearchGuard(max_ot_work=guard.ot_work - 1)),
        pytest.raises(WorkLimitExceeded, match="budget"),
    ):
        imagine_demo(index, episode, segments=4, frames_per_segment=20, exact=False, approx_candidates=16)
