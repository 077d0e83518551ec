"""Sharded search returns the single-process answer: same clip, same distance, in every backend."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from retrieval_fixtures import small_clips, small_episodes

from retrieval.imagine import imagine_demo
from retrieval.index import SKETCH_FIT_AT, ClipIndex, ClipInfo
from retrieval.sharded import ShardedIndex, ShardHit, merge_hits
from retrieval.store import ClipStore, NewClip


def _infos(tasks, offset: int = 0) -> list[ClipInfo]:
    return [
        ClipInfo(key=offset + i, clip_id=f"c{offset + i}", n_frames=30, task=str(t))
        for i, t in enumerate(tasks)
    ]


def _pair(n_clips: int, shards: int, seed: int, backend: str = "local"):
    world, clips, tasks = small_clips(n=n_clips, dim=24, seed=seed)
    single = ClipIndex(24, 30)
    sharded = ShardedIndex(24, 30, shards=shards, backend=backend)
    for index in (single, sharded):
        index.add(clips, _infos(tasks))
        index.remove(list(range(0, n_clips, 7)))
    return world, single, sharded


@pytest.mark.parametrize("shards", [1, 2, 3])
@pytest.mark.parametrize("n_clips", [60, 3 * SKETCH_FIT_AT + 100])
def test_sharded_answers_equal_the_single_index(shards, n_clips):
    world, single, sharded = _pair(n_clips, shards, seed=shards)
    assert len(sharded) == len(single) and sum(sharded.shard_sizes()) == len(single)
    for episode in small_episodes(world, n=3, seed=4):
        for metric in ("ot", "tcc"):
            a = imagine_demo(single, episode, metric=metric)
            b = imagine_demo(sharded, episode, metric=metric)
            assert a.clip_ids == b.clip_ids
            assert [s.distance for s in a.segments] == [s.distance for s in b.segments]
            assert all(s.certified for s in b.segments)
        approx = imagine_demo(sharded, episode, exact=False, approx_candidates=4)
        exact = imagine_demo(single, episode)
        for got, truth in zip(approx.segments, exact.segments, strict=True):
            if got.certified:  # an approximate answer never claims a certificate it lacks
                assert got.clip_id == truth.clip_id


def test_merge_takes_the_smallest_distance_then_the_smallest_key():
    def hit(d: float, key: int) -> ShardHit:
        return ShardHit(d, ClipInfo(key=key, clip_id=str(key), n_frames=3), 5, True, 0)

    merged = merge_hits([[hit(0.3, 4), hit(0.2, 9)], None, [hit(0.3, 1), hit(0.25, 2)]])
    assert [m.info.key for m in merged] == [1, 9]
    assert [m.candidates_scored for m in merged] == [10, 10]
    with pytest.raises(ValueError, match="no shard"):
        merge_hits([None, None])


def test_a_sharded_store_routes_writes_and_survives_reopen(tmp_path):
    world, clips, tasks = small_clips(n=SKETCH_FIT_AT + 40, dim=16, seed=3)
    new = [NewClip(c, f"c{i}", str(tasks[i]), None, {}) for i, c in enumerate(clips)]
    episode = small_episodes(world, n=1, seed=8)[0]
    with ClipStore(tmp_path / "one", dim=16) as plain:
        plain.add_many(new)
        plain.delete("c5")
        want = imagine_demo(plain, episode, include_embeddings=True)
    with ClipStore(tmp_path / "sharded", dim=16, shards=3) as store:
        store.add_many(new[:100])
        store.add_many(new[100:])
        store.delete("c5")
        assert sorted(store.index.shard_sizes()) == sorted(
            np.bincount([k % 3 for k in range(1, len(new) + 1) if k != 6], minlength=3).tolist()
        )  # SQLite row ids start at 1; c5 has key 6
    with ClipStore(tmp_path / "sharded", shards=3) as store:
        got = imagine_demo(store, episode, include_embeddings=True)
    assert got.clip_ids == want.clip_ids
    assert [s.distance for s in got.segments] == [s.distance for s in want.segments]
    np.testing.assert_array_equal(got.embeddings, want.embeddings)


def test_bad_shard_settings_are_refused(tmp_path):
    with pytest.raises(ValueError, match="shards must be"):
        ShardedIndex(8, shards=0)
    with pytest.raises(ValueError, match="unknown backend"):
        ShardedIndex(8, backend="dask")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="backend one of"):
        ClipStore(tmp_path / "s", dim=8, backend="dask")


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="Ray is an optional extra (rhyme[ray])")
def test_ray_shards_answer_like_the_single_index():
    world, single, sharded = _pair(SKETCH_FIT_AT + 200, 2, seed=5, backend="ray")
    try:
        for episode in small_episodes(world, n=2, seed=6):
            a = imagine_demo(single, episode)
            b = imagine_demo(sharded, episode)
            assert a.clip_ids == b.clip_ids
            assert [s.distance for s in a.segments] == [s.distance for s in b.segments]
    finally:
        sharded.close()
