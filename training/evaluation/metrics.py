"""The paper's two metrics, for one trial (a prompt and a rollout).

* Task Recall = |prompted ∩ completed| / |prompted|: how much of the demonstration the
  robot did.
* Task Imprecision = |attempted \\ prompted| / |attempted|: how much of what the robot
  touched was not asked for. ``attempted`` holds every completed task and every object
  moved beyond ``sim.tasks.ATTEMPT_EPS``; a rollout that attempts nothing scores 0.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence


def task_recall(prompted: Sequence[str], completed: Iterable[str]) -> float:
    wanted = set(prompted)
    if not wanted:
        raise ValueError("a prompt must show at least one task")
    return len(wanted & set(completed)) / len(wanted)


def task_imprecision(prompted: Sequence[str], attempted: Iterable[str]) -> float:
    touched = set(attempted)
    if not touched:
        return 0.0
    return len(touched - set(prompted)) / len(touched)


def summarise(trials: list[dict]) -> dict:
    """Mean recall and imprecision over trials (each with ``recall`` and ``imprecision``)."""
    if not trials:
        raise ValueError("no trials to summarise")
    n = len(trials)
    return {
        "task_recall": sum(t["recall"] for t in trials) / n,
        "task_imprecision": sum(t["imprecision"] for t in trials) / n,
        "trials": n,
    }
