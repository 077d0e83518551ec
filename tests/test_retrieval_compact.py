"""Compact storage: float16 clips, memory-mapped files, and bounds that stay exact for them."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from retrieval_fixtures import small_clips, small_episodes, unit_rows

from retrieval.distances import emd_distance, sinkhorn_distances
from retrieval.distances.bounds import centroid_lower_bound, certified, norm_excess, sliced_lower_bound
from retrieval.imagine import prepare_query
from retrieval.index import SKETCH_FIT_AT, ClipIndex, ClipInfo
from retrieval.rows import Rows, to_float32
from retrieval.search import SearchConfig, approximate_ot, certified_ot, scan


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.integers(0, 2**31 - 1),
    st.integers(1, 10),
    st.integers(1, 10),
    st.floats(0.9, 1.1),
    st.floats(0.9, 1.1),
)
def test_bounds_with_the_norm_excess_hold_for_rows_that_are_not_unit(seed, n, m, sx, sy):
    rng = np.random.default_rng(seed)
    x = unit_rows(rng, n, 6) * np.float32(sx)
    y = unit_rows(rng, m, 6) * np.float32(sy)
    emd = emd_distance(x, y)  # of the cost 1 - <x, y>, whatever the norms
    excess = norm_excess(x) + norm_excess(y)
    u, _ = np.linalg.qr(rng.standard_normal((6, 2)))
    assert certified(centroid_lower_bound(x, y), 0.0, 0.0, excess) <= emd + 1e-6
    assert certified(sliced_lower_bound(x, y, u), 0.0, 0.0, excess) <= emd + 1e-6


def test_without_the_norm_excess_the_bound_fails_for_long_rows():
    """The correction is needed: identical clips with |x| = 1.05 cost less than the plain bound claims."""
    rng = np.random.default_rng(0)
    x = unit_rows(rng, 8, 4) * np.float32(1.05)
    emd = emd_distance(x, x)  # 1 - 1.05^2 < 0 on the diagonal
    assert certified(centroid_lower_bound(x, x), 0.0, 0.0) > emd
    assert certified(centroid_lower_bound(x, x), 0.0, 0.0, 2 * norm_excess(x)) <= emd + 1e-9


def test_float16_distances_stay_within_1e3_of_float32():
    world, clips, _ = small_clips(n=300, dim=64, seed=4)
    query = prepare_query(small_episodes(world, n=1, seed=5)[0], 64, 4, 30)[0][0]
    d32 = sinkhorn_distances(query, clips)
    d16 = sinkhorn_distances(query, clips.astype(np.float16).astype(np.float32))
    # Each entry rounds by <= 2^-11 relative, so |delta <x, y>| <= 2^-11 |x| |y| ~ 4.9e-4.
    assert np.abs(d16 - d32).max() < 1e-3
    assert np.argmin(d16) == np.argmin(d32)


@pytest.mark.parametrize("mapped", [False, True])
@pytest.mark.parametrize("storage", ["float16", "float32"])
def test_certified_equals_the_exhaustive_scan_of_the_stored_rows(tmp_path, storage, mapped):
    world, clips, tasks = small_clips(n=SKETCH_FIT_AT + 200, dim=32, seed=2)
    directory = tmp_path / "index" if mapped else None
    index = ClipIndex(32, 30, capacity=64, storage=storage, directory=directory)  # grows several times
    infos = [ClipInfo(key=i, clip_id=str(i), n_frames=30, task=tasks[i]) for i in range(len(clips))]
    for start in range(0, len(clips), 100):
        index.add(clips[start : start + 100], infos[start : start + 100])
    index.remove(list(range(0, len(clips), 5)))
    assert index.embeddings.dtype == np.dtype(storage)
    if mapped:
        assert index.file_bytes() > 0 and (directory / "clips.bin").exists()
    pruned = 0
    for episode in small_episodes(world, n=2, seed=9):
        queries, _ = prepare_query(episode, 32, 4, 30)
        with index.lock.read():
            got = certified_ot(index, queries, SearchConfig())
            truth = scan(index, queries, "ot", SearchConfig())
            approx = approximate_ot(index, queries, SearchConfig(approx_candidates=8))
        for g, t, a in zip(got, truth, approx, strict=True):
            assert index.info(g.slot).clip_id == index.info(t.slot).clip_id
            assert g.distance == pytest.approx(t.distance, abs=1e-6)
            assert g.candidates_scored < len(index)
            if a.certified:  # never claimed wrongly
                assert a.slot == t.slot
        pruned += sum(g.stats["dual_pruned"] for g in got)
    assert pruned > 0  # the dual bound skipped some Sinkhorn solves, and the answers still equal the scan
    index.close()


def test_file_rows_grow_write_and_copy(tmp_path):
    rows = Rows((3, 2), np.float16, 2, tmp_path / "r.bin")
    data = np.arange(12, dtype=np.float32).reshape(2, 3, 2)
    rows.write(0, data)
    rows.grow(5, keep=2)
    rows.write(4, data[:1] + 100)
    rows.copy_row(4, 2)
    assert rows.in_file and rows.capacity == 5
    np.testing.assert_array_equal(rows.data[:2], data)
    np.testing.assert_array_equal(rows.data[2], data[0] + 100)
    assert (tmp_path / "r.bin").stat().st_size == 5 * 3 * 2 * 2
    assert rows.nbytes_resident(5) == 0
    rows.close()


def test_file_rows_are_read_back_by_pread_exactly(tmp_path):
    rng = np.random.default_rng(1)
    values = rng.standard_normal((50, 3, 4)).astype(np.float16)
    rows = Rows((3, 4), np.float16, 10, tmp_path / "r.bin")
    rows.grow(50, keep=0)
    rows.write(0, values)
    slots = np.array([49, 0, 7, 7, 23])
    np.testing.assert_array_equal(rows.take(slots), values[slots])
    np.testing.assert_array_equal(rows.block(5, 17), values[5:17])
    assert rows.take(np.array([], dtype=np.int64)).shape == (0, 3, 4)
    rows.close()


def _every_float16() -> np.ndarray:
    return np.arange(2**16, dtype=np.uint32).astype(np.uint16).view(np.float16)


def test_float16_widening_is_bit_exact_for_every_value():
    """All 65,536 float16 values (zeros, subnormals, normals, infinities, NaNs) widen like numpy's cast."""
    values = _every_float16()
    np.testing.assert_array_equal(
        to_float32(values).view(np.uint32), values.astype(np.float32).view(np.uint32)
    )


@pytest.mark.parametrize("in_file", [False, True])
def test_rows_widen_float16_as_they_are_read(tmp_path, in_file):
    values = _every_float16().reshape(-1, 4, 8)  # 2048 rows of every float16 bit pattern
    rows = Rows((4, 8), np.float16, len(values), tmp_path / "r.bin" if in_file else None)
    rows.write(0, values)
    slots = np.array([2047, 0, 7, 7, 1000, 31])
    wide = rows.take(slots, np.float32)
    assert wide.dtype == np.float32
    np.testing.assert_array_equal(wide.view(np.uint32), values[slots].astype(np.float32).view(np.uint32))
    block = rows.block(5, 17, np.float32)
    np.testing.assert_array_equal(block.view(np.uint32), values[5:17].astype(np.float32).view(np.uint32))
    assert rows.take(np.array([], dtype=np.int64), np.float32).shape == (0, 4, 8)
    assert rows.take(slots).dtype == np.float16  # stored dtype by default
    rows.close()


def test_unknown_storage_is_refused():
    with pytest.raises(ValueError, match="unknown storage"):
        ClipIndex(8, storage="int8")


def test_a_float16_on_disk_store_survives_reopen_and_answers_like_ram(tmp_path):
    from retrieval.imagine import imagine_demo
    from retrieval.store import INDEX_DIR, ClipStore, NewClip

    world, clips, tasks = small_clips(n=SKETCH_FIT_AT + 50, dim=16, seed=6)
    episode = small_episodes(world, n=1, seed=2)[0]
    with ClipStore(tmp_path / "s", dim=16, index_storage="float16", index_on_disk=True) as store:
        store.add_many([NewClip(c, f"c{i}", str(tasks[i]), None, {}) for i, c in enumerate(clips)])
        assert (tmp_path / "s" / INDEX_DIR / "clips.bin").exists()
        first = imagine_demo(store, episode)
    assert not (tmp_path / "s" / INDEX_DIR).exists()  # the files are a cache, gone with the store
    with ClipStore(tmp_path / "s", index_storage="float16", index_on_disk=True) as store:
        again = imagine_demo(store, episode)
        assert len(store) == len(clips) and store.index.file_bytes() > 0
    with ClipStore(tmp_path / "s", read_only=True, index_storage="float16", index_on_disk=True) as ro:
        assert ro.index.directory is not None and ro.index.directory.parent != tmp_path / "s"
        read_only = imagine_demo(ro, episode)
    ram = ClipIndex.from_arrays(
        clips.astype(np.float16).astype(np.float32), clip_ids=[f"c{i}" for i in range(len(clips))]
    )
    exact = imagine_demo(ram, episode)
    assert first.clip_ids == again.clip_ids == read_only.clip_ids
    assert first.clip_ids == exact.clip_ids


def test_unknown_index_storage_is_a_clear_error(tmp_path):
    from retrieval.store import ClipStore

    with pytest.raises(ValueError, match="unknown index storage 'bf16'"):
        ClipStore(tmp_path / "s", dim=4, index_storage="bf16")
