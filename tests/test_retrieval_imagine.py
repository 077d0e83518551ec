"""Imagine-Demo contract: segments, resampling, errors, the recall audit, the offline command."""

from __future__ import annotations

import json

import numpy as np
import pytest
from retrieval_fixtures import small_clips, small_episodes
from typer.testing import CliRunner

from retrieval.errors import EmptyStore, InvalidRequest
from retrieval.imagine import RecallMonitor, imagine_demo, prepare_query
from retrieval.index import ClipIndex
from retrieval.resample import resample_indices, segment_bounds
from retrieval.store import ClipStore, NewClip


def test_segment_bounds_give_the_remainder_to_the_last():
    assert segment_bounds(10, 4) == [(0, 2), (2, 4), (4, 6), (6, 10)]
    assert segment_bounds(4, 4) == [(0, 1), (1, 2), (2, 3), (3, 4)]
    with pytest.raises(ValueError, match="fewer than the 5 segments"):
        segment_bounds(4, 5)


def test_resampling_is_evenly_spaced_and_keeps_the_ends():
    np.testing.assert_array_equal(resample_indices(5, 3), [0, 2, 4])
    np.testing.assert_array_equal(resample_indices(2, 4), [0, 0, 1, 1])
    idx = resample_indices(61, 30)
    assert idx[0] == 0 and idx[-1] == 60 and np.all(np.diff(idx) >= 1)


def test_result_reports_segments_in_order_with_reg():
    world, clips, tasks = small_clips(n=300, dim=32)
    index = ClipIndex.from_arrays(clips, tasks=tasks)
    episode = small_episodes(world, 1)[0]
    result = imagine_demo(index, episode, segments=3, frames_per_segment=20, reg=0.1)
    assert [(s.start, s.end) for s in result.segments] == segment_bounds(len(episode), 3)
    assert result.reg == 0.1 and result.metric == "ot" and result.exact
    assert all(s.certified and s.distance > 0 for s in result.segments)
    assert result.to_dict()["segments"][0]["clip_id"] == result.clip_ids[0]


def test_synthetic_retrieval_finds_the_right_task():
    world, clips, tasks = small_clips(n=600, dim=32)
    index = ClipIndex.from_arrays(clips, tasks=tasks)
    from retrieval.synthetic import make_episodes

    episodes, task_lists = make_episodes(world, 3, frames_per_task=40, seed=11)
    hits = [
        seg.task == str(want)
        for ep, want_tasks in zip(episodes, task_lists, strict=True)
        for seg, want in zip(imagine_demo(index, ep).segments, want_tasks, strict=True)
    ]
    assert np.mean(hits) >= 0.75


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"segments": 0}, "segments must be"),
        ({"frames_per_segment": 0}, "frames_per_segment must be"),
        ({"metric": "l2"}, "metric must be"),
        ({"reg": 1e-5}, "reg must be"),
        ({"segments": 500}, "segments must be"),
    ],
)
def test_bad_parameters_are_invalid_requests(kwargs, message):
    _, clips, _ = small_clips(n=20, dim=8)
    with pytest.raises(InvalidRequest, match=message):
        imagine_demo(ClipIndex.from_arrays(clips), clips[0], **kwargs)


def test_fewer_frames_than_segments_and_empty_store(tmp_path):
    _, clips, _ = small_clips(n=20, dim=8)
    with pytest.raises(InvalidRequest, match="fewer than the 4 segments"):
        imagine_demo(ClipIndex.from_arrays(clips), clips[0][:3])
    with ClipStore(tmp_path) as store, pytest.raises(EmptyStore):
        imagine_demo(store, clips[0])


def test_recall_monitor_audits_approximate_answers():
    world, clips, _ = small_clips(n=400, dim=32)
    index = ClipIndex.from_arrays(clips)
    monitor = RecallMonitor(audit_rate=1.0, seed=0)
    for ep in small_episodes(world, 2):
        result = imagine_demo(index, ep, exact=False, approx_candidates=400, recall_monitor=monitor)
    assert monitor.audited == 8
    assert result.recall_estimate == 1.0  # every clip was a candidate, so every answer is exact


def test_rhyme_imagine_command_answers_every_episode(tmp_path):
    from rhyme_cli import app

    world, clips, tasks = small_clips(n=80, dim=16)
    with ClipStore(tmp_path / "store") as store:
        store.add_many([NewClip(c, task=str(t)) for c, t in zip(clips, tasks, strict=True)])
    episodes = small_episodes(world, 3)
    np.savez(tmp_path / "robot.npz", **{f"ep{i}": e for i, e in enumerate(episodes)})
    out = tmp_path / "out" / "imagined.json"
    result = CliRunner().invoke(
        app,
        [
            "imagine",
            "--store",
            str(tmp_path / "store"),
            "--robot-embeddings",
            str(tmp_path / "robot.npz"),
            "--out",
            str(out),
            "--out-embeddings",
            str(tmp_path / "imagined.npz"),
        ],
    )
    assert result.exit_code == 0, result.output
    summary = json.loads(out.read_text())
    assert sorted(summary["episodes"]) == ["ep0", "ep1", "ep2"]
    with ClipStore(tmp_path / "store", read_only=True) as store:
        for name, ep in zip(["ep0", "ep1", "ep2"], episodes, strict=True):
            want = imagine_demo(store, ep)
            assert [s["clip_id"] for s in summary["episodes"][name]["segments"]] == want.clip_ids
    with np.load(tmp_path / "imagined.npz") as npz:
        assert npz["ep0"].shape == (4 * 30, 16)


def test_prepare_query_normalises_rows():
    q, bounds = prepare_query(np.full((8, 4), 2.0), 4, 2, 3)
    assert q.shape == (2, 3, 4) and bounds == [(0, 4), (4, 8)]
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-6)
