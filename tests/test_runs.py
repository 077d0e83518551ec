"""The run directory (training.runs.RunDir) and the step loop both trainers share (training.train_loop)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from training.encoder.config import EncoderConfig
from training.policy.config import PolicyConfig
from training.runs import RunDir
from training.train_loop import Schedule, run_steps


def test_config_and_meta_live_apart_and_round_trip(tmp_path: Path) -> None:
    run = RunDir(tmp_path / "run")
    cfg = PolicyConfig(steps=7)
    run.write(cfg, {"data": "data/small", "demonstrator": "sphere-easy"})
    assert PolicyConfig.load(run.config_path) == cfg  # Config.load reads the config file back
    assert run.config(PolicyConfig) == cfg
    assert run.meta() == {"data": "data/small", "demonstrator": "sphere-easy"}
    with pytest.raises(ValueError, match=r"\['demonstrator'\] belong in run.json"):
        run.write({**cfg.to_dict(), "demonstrator": "x"}, {})


def test_a_run_of_the_older_layout_reads_the_same(tmp_path: Path) -> None:
    """Runs written before run.json kept their run keys inside config.json."""
    path = tmp_path / "old"
    path.mkdir()
    cfg = EncoderConfig(steps=5)
    (path / "config.json").write_text(
        json.dumps({**cfg.to_dict(), "data": "d", "demonstrator": "sphere-hard"})
    )
    run = RunDir(path)
    assert run.config(EncoderConfig) == cfg
    assert run.meta() == {"data": "d", "demonstrator": "sphere-hard"}


def test_missing_and_damaged_files_say_what_to_do(tmp_path: Path) -> None:
    run = RunDir(tmp_path / "none")
    assert run.meta() == {} and run.latest() is None and run.resume_state() is None
    assert run.config(EncoderConfig, default=EncoderConfig(steps=3)).steps == 3
    with pytest.raises(FileNotFoundError, match="no config.json"):
        run.config(EncoderConfig)
    broken = RunDir(tmp_path / "broken")
    broken.path.mkdir()
    broken.config_path.write_text("{not json")
    with pytest.raises(ValueError, match="is not valid JSON.*restore it or retrain"):
        broken.config(EncoderConfig)


class _Counter:
    """A trainer whose every step costs one second of its own clock."""

    def __init__(self, step: int = 0) -> None:
        self.step, self.elapsed = step, float(step)

    def train_step(self) -> dict[str, float]:
        self.step += 1
        self.elapsed += 1.0
        return {"loss": 1.0 / self.step}

    def state(self) -> dict[str, int]:
        return {"step": self.step}


def _steps(run: RunDir) -> list[int]:
    return [r["step"] for r in run.metrics()]


def test_the_loop_logs_checkpoints_and_stops_on_its_budget(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    run = RunDir(tmp_path / "run")
    run.path.mkdir()
    trainer, plots = _Counter(), []
    schedule = Schedule(steps=100, max_minutes=7 / 60, log_every=3, checkpoint_every=4, keep_checkpoints=0)
    run_steps(
        run,
        trainer,
        trainer.train_step,
        trainer.state,
        schedule,
        resumed=False,
        desc="t",
        progress=False,
        on_checkpoint=lambda: plots.append(trainer.step),
    )
    assert trainer.step == 7  # 7 s of budget at 1 s a step
    assert _steps(run) == [1, 3, 6, 7]  # step 1, every 3rd, and the last
    assert [p.name for p in run.checkpoint_paths()] == ["step_000004.pt", "step_000007.pt"]
    assert plots == [4]
    warned = capsys.readouterr().err
    assert "stopped by its time budget" in warned and "after 7 of 100 steps" in warned

    # Resumed with a larger budget: the saved newest checkpoint is not rewritten, the log goes on.
    run.truncate_logs(trainer.step)
    run_steps(
        run,
        trainer,
        trainer.train_step,
        trainer.state,
        Schedule(steps=9, log_every=3, checkpoint_every=4),
        resumed=True,
        desc="t",
        progress=False,
    )
    assert trainer.step == 9 and _steps(run) == [1, 3, 6, 7, 9]
    assert "time budget" not in capsys.readouterr().err  # it reached its steps
    assert [p.name for p in run.checkpoint_paths()][-2:] == ["step_000008.pt", "step_000009.pt"]


def test_truncating_drops_the_rows_past_the_resumed_checkpoint(tmp_path: Path) -> None:
    run = RunDir(tmp_path)
    run.metrics_path.write_text("".join(json.dumps({"step": s}) + "\n" for s in (1, 10, 20, 30)))
    run.truncate_logs(20)
    assert _steps(run) == [1, 10, 20]
