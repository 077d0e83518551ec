"""The step loop every trainer runs: time budget, progress bar, metrics rows, checkpoints.

::

    while trainer.step < steps and trainer.elapsed < 60 * max_minutes:
        row = step()                       # {"loss": ..., ...} of the step just taken
        log {"step", "elapsed_s", **row}   # at step 1, every log_every, and the last step
        checkpoint                         # every checkpoint_every, and the last step

A trainer keeps its own ``step`` and ``elapsed`` (seconds of training, carried across
resumes in its checkpoints), so a budget spent before a restart stays spent.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import IO, Any, Protocol

from training.runs import RunDir


class Trainer(Protocol):
    step: int
    elapsed: float


@dataclass(frozen=True)
class Schedule:
    """How long a run trains and how often it logs and checkpoints (from its config)."""

    steps: int
    max_minutes: float = 0.0  # 0 = no time limit
    log_every: int = 25
    checkpoint_every: int = 500
    keep_checkpoints: int = 0  # 0 = keep all

    @classmethod
    def of(cls, cfg: Any) -> Schedule:
        return cls(cfg.steps, cfg.max_minutes, cfg.log_every, cfg.checkpoint_every, cfg.keep_checkpoints)

    @property
    def budget_s(self) -> float:
        return self.max_minutes * 60.0 if self.max_minutes > 0 else float("inf")


def _log(log: IO[str], trainer: Trainer, row: Mapping[str, Any]) -> None:
    log.write(json.dumps({"step": trainer.step, "elapsed_s": round(trainer.elapsed, 2), **row}) + "\n")
    log.flush()


def run_steps(
    run: RunDir,
    trainer: Trainer,
    step: Callable[[], Mapping[str, Any]],
    state: Callable[[], dict[str, Any]],
    schedule: Schedule,
    *,
    resumed: bool,
    desc: str,
    postfix: Sequence[str] = ("loss",),
    progress: bool = True,
    on_checkpoint: Callable[[], None] | None = None,
    on_step: Callable[[int], None] | None = None,
) -> None:
    """Train ``trainer`` until ``schedule.steps`` or its time budget; log and checkpoint in ``run``.

    ``step`` takes one optimisation step and returns its losses; ``state`` is the checkpoint
    to write. ``resumed``: the trainer was loaded from the run's newest checkpoint, which
    therefore needs no rewrite when no step is left to take. ``on_checkpoint`` runs after
    each periodic checkpoint, ``on_step(step)`` after every step.
    """
    from tqdm.auto import tqdm

    bar = tqdm(total=schedule.steps, initial=trainer.step, disable=not progress, desc=desc)
    saved = trainer.step if resumed else -1
    logged = trainer.step
    row: Mapping[str, Any] | None = None
    with run.metrics_path.open("a") as log:
        while trainer.step < schedule.steps and trainer.elapsed < schedule.budget_s:
            row = step()
            bar.update(1)
            if trainer.step % schedule.log_every == 0 or trainer.step == 1:
                _log(log, trainer, row)
                logged = trainer.step
                bar.set_postfix({k: f"{row[k]:.3f}" for k in postfix if row.get(k) is not None})
            if trainer.step % schedule.checkpoint_every == 0:
                run.save(state(), schedule.keep_checkpoints)
                saved = trainer.step
                if on_checkpoint is not None:
                    on_checkpoint()
            if on_step is not None:
                on_step(trainer.step)
        if row is not None and logged != trainer.step:  # the last step is always logged
            _log(log, trainer, row)
    bar.close()
    if saved != trainer.step:
        run.save(state(), schedule.keep_checkpoints)
    if trainer.step < schedule.steps:
        # A run that stops short looks finished to every later stage: say so where it is seen.
        print(
            f"{run.path}: stopped by its time budget ({schedule.max_minutes:g} min of training, "
            f"time the process was paused included) after {trainer.step} of {schedule.steps} steps; "
            "train it on with a larger max_minutes (0 = no limit)",
            file=sys.stderr,
        )
