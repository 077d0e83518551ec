"""``benchmarks/imagined_pairs.py`` on the tiny reproduction: the run's own scores and the
state oracle's answers to the same chunks."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # needs the tiny reproduction

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "imagined_pairs.py"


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
        assert oracle["chance"] == ours["chance"] and oracle["chop_bound"] == ours["chop_bound"]
        for scores in (ours, oracle):
            assert 0.0 <= scores["episodes_complete"] <= scores["chop_bound"] <= 1.0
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
