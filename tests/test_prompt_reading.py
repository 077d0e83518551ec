"""``benchmarks/prompt_reading.py``: a policy's skill transformer read with each prompt source."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "prompt_reading.py"
sys.path.insert(0, str(SCRIPT.parent))

from prompt_reading import step_tasks  # noqa: E402


def test_each_step_is_labelled_with_the_segment_that_holds_it():
    labels = step_tasks(7, [("kettle", 0, 3), ("microwave", 4, 6)])
    assert list(labels) == ["kettle"] * 3 + [""] + ["microwave"] * 2 + [""]


@pytest.mark.slow  # needs the tiny reproduction
def test_every_task_start_is_decided_for_every_source(tiny_reproduction, tiny_dataset, tmp_path):
    from rhyme_data.dataset import KitchenDataset

    demo = sorted(p.name for p in (tiny_reproduction / "encoders").iterdir())[0]
    policies = tiny_reproduction / "policies" / demo
    out = tmp_path / "reading.json"
    evaluation = next((tiny_reproduction / "eval" / demo).glob("rhyme-ot*.json"))
    args = ["--variant", "rhyme", str(policies / "rhyme-ot"), str(evaluation)]
    args += ["--variant", "oracle", str(policies / "oracle"), "-"]
    subprocess.run(
        [sys.executable, str(SCRIPT), *args, "--data", str(tiny_dataset), "--out", str(out)],
        check=True,
        capture_output=True,
    )
    report = json.loads(out.read_text())
    assert report["command"].startswith("python benchmarks/prompt_reading.py --variant rhyme")
    rhyme, oracle = report["variants"]["rhyme"], report["variants"]["oracle"]
    assert rhyme["following"]["trials"] == json.loads(evaluation.read_text())["trials"]
    assert "following" not in oracle  # no evaluation given
    robot = [ep for ep in KitchenDataset(tiny_dataset).episodes("robot") if ep.segments]
    assert "imagined" in rhyme and "imagined" not in oracle  # only a rhyme mode imagines demos
    for source in ("robot", "imagined", "paired"):
        figures = rhyme[source]
        assert figures["episodes"] == len(robot)
        assert figures["decisions"] == sum(len(ep.segments) for ep in robot)
        assert 0.0 <= figures["decision_hit"] <= 1.0
        assert 0.0 <= figures["first_decision_hit"] <= 1.0
    assert rhyme["eval"]["episodes"] == len(list(KitchenDataset(tiny_dataset).episodes("eval", demo)))
