"""Certified search equals the exhaustive top-1; approximate mode's certificate is honest; TCC scans."""

from __future__ import annotations

import numpy as np
import pytest
from retrieval_fixtures import small_clips, small_episodes, unit_rows

from retrieval.distances import sinkhorn_distances, tcc_distance_reference
from retrieval.imagine import imagine_demo, prepare_query
from retrieval.index import SKETCH_FIT_AT, ClipIndex, ClipInfo
from retrieval.search import SearchConfig, approximate_ot, certified_ot, scan, scan_distances


def _exhaustive_best(index: ClipIndex, query: np.ndarray) -> tuple[str, float]:
    """Brute force through the public pairwise function, independent of the search code."""
    dist = sinkhorn_distances(query, index.embeddings)
    i = int(np.argmin(dist))
    return index.info(i).clip_id, float(dist[i])


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("n_clips", [40, SKETCH_FIT_AT + 300])
def test_certified_top1_equals_exhaustive_on_random_stores(seed, n_clips):
    world, clips, tasks = small_clips(n=n_clips, dim=32, seed=seed)
    index = ClipIndex.from_arrays(clips, tasks=tasks)
    assert (index.directions is not None) == (n_clips >= SKETCH_FIT_AT)
    episodes = small_episodes(world, n=2, seed=seed + 10)
    for episode in episodes:
        queries, _ = prepare_query(episode, index.dim, 4, 30)
        with index.lock.read():
            hits = certified_ot(index, queries, SearchConfig())
        for query, hit in zip(queries, hits, strict=True):
            clip_id, best = _exhaustive_best(index, query)
            assert index.info(hit.slot).clip_id == clip_id
            assert hit.distance == pytest.approx(best, abs=1e-6)
            assert hit.certified
            assert hit.candidates_scored <= n_clips


def test_certified_search_with_unstructured_data_and_deletes():
    rng = np.random.default_rng(7)
    clips = unit_rows(rng, 600, 20, 16)
    index = ClipIndex.from_arrays(clips)
    index.remove(list(range(0, 600, 3)))  # slots move around
    for _ in range(5):
        query = unit_rows(rng, 1, 25, 16)
        with index.lock.read():
            hit = certified_ot(index, query, SearchConfig(first_batch=4))[0]
        clip_id, best = _exhaustive_best(index, query[0])
        assert index.info(hit.slot).clip_id == clip_id
        assert int(clip_id) % 3 != 0


def test_duplicate_clips_are_both_candidates_for_the_top1():
    """Exact duplicates score equal up to GEMM rounding (~1e-7); either may win, never another clip."""
    rng = np.random.default_rng(8)
    clip = unit_rows(rng, 30, 8)
    others = unit_rows(rng, 50, 30, 8)
    index = ClipIndex.from_arrays(np.concatenate([others, clip[None], clip[None]]))
    with index.lock.read():
        hits = certified_ot(index, clip[None], SearchConfig())
        exhaustive = scan(index, clip[None], "ot", SearchConfig())
    assert index.info(hits[0].slot).clip_id in ("50", "51")
    assert index.info(exhaustive[0].slot).clip_id in ("50", "51")
    assert hits[0].distance == pytest.approx(exhaustive[0].distance, abs=1e-6)


def test_approximate_mode_certificate_is_never_wrong():
    world, clips, tasks = small_clips(n=700, dim=32, seed=4)
    index = ClipIndex.from_arrays(clips, tasks=tasks)
    for episode in small_episodes(world, n=3, seed=5):
        queries, _ = prepare_query(episode, index.dim, 4, 30)
        with index.lock.read():
            approx = approximate_ot(index, queries, SearchConfig(approx_candidates=8))
            exact = certified_ot(index, queries, SearchConfig())
        for a, e in zip(approx, exact, strict=True):
            assert a.candidates_scored == 8
            assert a.distance >= e.distance - 1e-9
            if a.certified:
                assert a.slot == e.slot


def test_scan_distances_match_pairwise_functions():
    world, clips, _ = small_clips(n=30, dim=16, frames=12)
    index = ClipIndex.from_arrays(clips)
    query = small_episodes(world, n=1)[0][:20]
    cfg = SearchConfig()
    with index.lock.read():
        np.testing.assert_allclose(
            scan_distances(index, query, "ot", cfg), sinkhorn_distances(query, clips), atol=2e-6
        )
        tcc = scan_distances(index, query, "tcc", cfg)
    np.testing.assert_allclose(tcc, [tcc_distance_reference(query, c) for c in clips], rtol=1e-4, atol=1e-6)


def test_exact_tcc_imagine_is_the_full_scan_argmin():
    world, clips, tasks = small_clips(n=60, dim=16, frames=10)
    index = ClipIndex.from_arrays(clips, tasks=tasks)
    episode = small_episodes(world, n=1)[0]
    result = imagine_demo(index, episode, metric="tcc", segments=2, frames_per_segment=10)
    queries, _ = prepare_query(episode, index.dim, 2, 10)
    for query, seg in zip(queries, result.segments, strict=True):
        ref = [tcc_distance_reference(query, c) for c in clips]
        assert seg.clip_id == str(int(np.argmin(ref)))
        assert seg.candidates_scored == 60


def test_clip_info_and_keys_survive_swap_removal():
    rng = np.random.default_rng(9)
    index = ClipIndex(8, 5)
    index.add(unit_rows(rng, 4, 5, 8), [ClipInfo(key=10 + i, clip_id=f"k{i}", n_frames=5) for i in range(4)])
    assert index.remove([11]) == 1
    assert sorted(index.info(s).clip_id for s in range(len(index))) == ["k0", "k2", "k3"]
    assert 11 not in index and 13 in index
