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


def per_task_completion(trials: list[dict]) -> dict[str, float]:
    """For each task that some prompt shows: the share of those trials that completed it."""
    shown: dict[str, int] = {}
    done: dict[str, int] = {}
    for t in trials:
        for task in t["prompted"]:
            shown[task] = shown.get(task, 0) + 1
            done[task] = done.get(task, 0) + int(task in t["completed"])
    return {task: round(done[task] / n, 4) for task, n in sorted(shown.items())}


def diagnostics(trials: list[dict]) -> dict:
    """What the two metrics hide, over trials with ``prompted``, ``completed``, ``attempted``, ``recall``.

    * ``first_task_attempted`` / ``first_task_completed``: share of rollouts that moved / finished
      the prompt's first task, i.e. whether the policy read the prompt at all, apart from
      whether it could then execute it;
    * ``tasks_completed_per_trial``: any task, prompted or not;
    * ``task_recall_stderr``: standard error of the mean recall over trials (trials that
      share a prompt are correlated, so this understates the spread between runs);
    * ``per_task_completion``: for each prompted task, the share of its trials that did it.
    """
    if not trials:
        raise ValueError("no trials to summarise")
    n = len(trials)
    recalls = [t["recall"] for t in trials]
    mean = sum(recalls) / n
    var = sum((r - mean) ** 2 for r in recalls) / (n - 1) if n > 1 else 0.0
    return {
        "first_task_attempted": sum(t["prompted"][0] in t["attempted"] for t in trials) / n,
        "first_task_completed": sum(t["prompted"][0] in t["completed"] for t in trials) / n,
        "tasks_completed_per_trial": sum(len(t["completed"]) for t in trials) / n,
        "task_recall_stderr": (var / n) ** 0.5,
        "per_task_completion": per_task_completion(trials),
    }
