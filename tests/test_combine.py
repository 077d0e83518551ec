"""``rhyme reproduce-combine``: one report from runs that each evaluated some demonstrators."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rhyme_cli import app

pytestmark = pytest.mark.slow  # builds on the tiny reproduction


def split_run(full: Path, out: Path, demos: list[str], data: Path, **config_changes) -> Path:
    """A run holding ``full``'s evaluations of ``demos`` only, as a run of those would."""
    out.mkdir(parents=True)
    for demo in demos:
        shutil.copytree(full / "eval" / demo, out / "eval" / demo)
        (out / "policies").mkdir(exist_ok=True)
        (out / "policies" / demo).symlink_to(full / "policies" / demo)
    config = {**json.loads((full / "reproduce.json").read_text()), "demonstrators": demos, **config_changes}
    (out / "reproduce.json").write_text(json.dumps(config))
    timings = json.loads((full / "timings.json").read_text())
    stages = {k: v for k, v in timings["stages"].items() if k == "data" or k.split("/")[-1] in demos}
    (out / "timings.json").write_text(json.dumps({"stages": stages, "invocations_s": [sum(stages.values())]}))
    (out / "manifest.json").write_text(json.dumps({"data": str(data)}))
    (out / "commands.txt").write_text(f"rhyme reproduce --demonstrator {' --demonstrator '.join(demos)}\n")
    return out


def combine_cli(*args: str):
    return CliRunner().invoke(app, ["reproduce-combine", *args])


def test_combined_runs_report_what_the_single_run_reported(tiny_reproduction, tiny_dataset, tmp_path):
    full = json.loads((tiny_reproduction / "results.json").read_text())
    a = split_run(tiny_reproduction, tmp_path / "a", ["sphere-easy"], tiny_dataset)
    b = split_run(
        tiny_reproduction, tmp_path / "b", ["sphere-medium", "sphere-hard"], tiny_dataset, workers=7
    )
    out = tmp_path / "both"
    result = combine_cli(str(b), str(a), "--out", str(out))
    assert result.exit_code == 0, result.output
    doc = json.loads((out / "results.json").read_text())
    assert doc["results"] == full["results"] and doc["robot_prompts"] == full["robot_prompts"]
    assert doc["targets"] == full["targets"] and doc["holdout"] == full["holdout"]
    assert doc["task_steering"] == full["task_steering"] and set(doc["task_steering"]) == set(full["results"])
    assert doc["config"]["demonstrators"] == ["sphere-easy", "sphere-medium", "sphere-hard"]
    lines = doc["command"].split(" && ")  # each run's commands, then this one's (here pytest's argv)
    assert lines[:2] == [(b / "commands.txt").read_text().strip(), (a / "commands.txt").read_text().strip()]
    assert len(lines) == 3
    assert doc["invocations"] == 2
    assert set(doc["stage_seconds"]) == {k for k in full["stage_seconds"]}
    sources = json.loads((out / "sources.json").read_text())
    assert sources["sphere-easy"]["run"] == str(a) and sources["sphere-hard"]["run"] == str(b)
    assert "Task steering" in (out / "REPORT.md").read_text() and (out / "results.png").is_file()
    imagined = [sys.executable, str(Path(__file__).resolve().parents[1] / "benchmarks" / "imagined_pairs.py")]
    subprocess.run([*imagined, "--run", str(out), "--out", str(tmp_path / "c.json")], check=True)
    subprocess.run(
        [
            *imagined,
            "--run",
            str(tiny_reproduction),
            "--data",
            str(tiny_dataset),
            "--out",
            str(tmp_path / "f.json"),
        ],
        check=True,
    )
    scores = [json.loads((tmp_path / f).read_text()) for f in ("c.json", "f.json")]
    assert {k: v for k, v in scores[0].items() if k != "command"} == {
        k: v for k, v in scores[1].items() if k != "command"
    }
    again = combine_cli(str(b), str(a), "--out", str(out))  # a rerun rewrites, and records its command once
    assert (
        again.exit_code == 0 and json.loads((out / "results.json").read_text())["command"] == doc["command"]
    )


def test_runs_of_other_experiments_are_refused_with_the_difference(tiny_reproduction, tiny_dataset, tmp_path):
    a = split_run(tiny_reproduction, tmp_path / "a", ["sphere-easy"], tiny_dataset)
    twice = split_run(tiny_reproduction, tmp_path / "twice", ["sphere-easy", "sphere-hard"], tiny_dataset)
    result = combine_cli(str(a), str(twice), "--out", str(tmp_path / "o1"))
    assert result.exit_code != 0 and "sphere-easy is evaluated in both" in result.output

    steps = split_run(tiny_reproduction, tmp_path / "steps", ["sphere-hard"], tiny_dataset, policy_steps=99)
    result = combine_cli(str(a), str(steps), "--out", str(tmp_path / "o2"))
    assert result.exit_code != 0 and "configs (policy_steps)" in result.output

    other_data = tmp_path / "other-data"
    other_data.mkdir()
    card = json.loads((tiny_dataset / "card.json").read_text())
    (other_data / "card.json").write_text(json.dumps({**card, "seed": card["seed"] + 1}))
    seed = split_run(tiny_reproduction, tmp_path / "seed", ["sphere-hard"], other_data)
    result = combine_cli(str(a), str(seed), "--out", str(tmp_path / "o3"))
    assert result.exit_code != 0 and "datasets (seed)" in result.output

    result = combine_cli(str(a), "--out", str(tmp_path / "o4"))
    assert result.exit_code != 0 and "at least two runs" in result.output
    result = combine_cli(str(a), str(tmp_path / "none"), "--out", str(tmp_path / "o5"))
    assert result.exit_code != 0 and "not a reproduction run" in result.output
    for name in ("o1", "o2", "o3", "o4", "o5"):
        assert not (tmp_path / name).exists()  # nothing written for a refused combination
