"""``benchmarks/imagined_pairs.py`` on the tiny reproduction: the run's own scores and the
state oracle's answers to the same chunks."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "imagined_pairs.py"


@pytest.mark.slow  # needs the tiny reproduction
def test_the_state_oracle_answers_the_runs_chunks_with_play_clips(tiny_reproduction, tiny_dataset, tmp_path):
    out = tmp_path / "imagined.json"
    args = ["--run", str(tiny_reproduction), "--data", str(tiny_dataset), "--state-oracle", "--out", str(out)]
    subprocess.run([sys.executable, str(SCRIPT), *args], check=True, capture_output=True)
    report = json.loads(out.read_text())
    assert report["command"].startswith("python benchmarks/imagined_pairs.py --run")
    demos = [d for d in report if d != "command"]
    assert demos
    for demo in demos:
        ours, oracle = report[demo]["rhyme-ot"], report[demo]["state_oracle"]
        assert oracle["segments"] == ours["segments"] > 0  # the same chunks, every one answered
        for bound in ("chance", "chop_bound", "pool_bound"):  # the chunks', not the answers'
            assert oracle[bound] == ours[bound]
        for scores in (ours, oracle):
            for share in ("episodes_complete", "chop_bound", "pool_bound"):
                assert 0.0 <= scores[share] <= 1.0
            assert 0.0 <= scores["task_hit_rate"] <= 1.0


def test_state_answers_keep_each_chunk_and_name_a_play_clip(tiny_dataset):
    sys.path.insert(0, str(SCRIPT.parent))
    from imagined_pairs import state_oracle_answers

    from rhyme_data.dataset import KitchenDataset
    from training.policy.prompts import clip_id_of

    ds = KitchenDataset(tiny_dataset)
    demo = next(d for d in ("sphere-easy", "sphere-medium", "sphere-hard") if list(ds.episodes("play", d)))
    episode = next(iter(ds.episodes("robot")))
    n = len(episode["states"])
    answers = {episode.path: {"segments": [{"start": 0, "end": n // 2}, {"start": n // 2, "end": n}]}}
    got = state_oracle_answers(ds, answers, demo)
    clips = {clip_id_of(ep.path) for ep in ds.episodes("play", demo)}
    segments = got[episode.path]["segments"]
    assert [(s["start"], s["end"]) for s in segments] == [(0, n // 2), (n // 2, n)]
    assert all(s["clip_id"] in clips for s in segments)


def _pool_bound():
    sys.path.insert(0, str(SCRIPT.parent))
    from imagined_pairs import pool_can_show_exactly

    return pool_can_show_exactly


@pytest.mark.parametrize(
    ("truths", "pool", "expected"),
    [
        (["a", "b", "c"], [{"a"}, {"b"}, {"c"}, {"d"}], True),  # one task per clip: the chunks decide
        (["a", "b", "b"], [{"a"}, {"b"}, {"c"}], False),  # c's chunk was lost to b
        (["a", "b", "b"], [{"a", "b"}, {"b", "c"}], True),  # a second task per clip brings c back
        (["a", "b", "c"], [{"a", "d"}, {"b", "c"}], False),  # every clip of a brings d, not the robot's
        (["a", "a", "a"], [{"a", "b"}, {"a", "c"}], True),  # two picks of a's chunks cover b and c
    ],
)
def test_the_pool_bound_asks_for_hits_that_together_show_exactly_the_robots_tasks(truths, pool, expected):
    task_sets = {frozenset(t) for t in pool}
    assert _pool_bound()(truths, {"a", "b", "c"}, task_sets) is expected


def test_score_run_reports_the_pool_bound_beside_the_chop_bound():
    sys.path.insert(0, str(SCRIPT.parent))
    from imagined_pairs import score_run

    robot = {"ep": [("a", 0, 10), ("b", 10, 20), ("c", 20, 30)]}
    clips = {"x": {"a", "b"}, "y": {"b", "c"}, "z": {"c", "d"}}
    answers = {
        "ep": {
            "segments": [{"start": 0, "end": 10, "clip_id": "x"}, {"start": 10, "end": 30, "clip_id": "z"}]
        }
    }
    scores = score_run(answers, robot, clips)
    assert scores["chop_bound"] == 0.0  # two chunks cannot name three tasks by their dominant ones
    assert scores["pool_bound"] == 1.0  # but x then y shows exactly a, b, c
    assert scores["episodes_complete"] == 0.0  # z brought d
    assert scores["clips_used"] == 2 and scores["top10_share"] == 1.0
