"""The per-trial metrics (a prompt and a rollout): the paper's two, and exact match.

* Task Recall = |prompted ∩ completed| / |prompted|: how much of the demonstration the
  robot did.
* Task Imprecision = |attempted \\ prompted| / |attempted|: how much of what the robot
  touched was not asked for. ``attempted`` holds every completed task and every object
  moved beyond ``sim.tasks.ATTEMPT_EPS``; a rollout that attempts nothing scores 0.
* Exact match = [set(completed) == set(prompted)]: it did every prompted task and no other.

What these hide (a policy that ignores its prompt still scores most of the recall) is
measured by ``training.evaluation.prompting``; summaries over trials and policy seeds are in
``training.evaluation.summary``.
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


def exact_match(prompted: Sequence[str], completed: Iterable[str]) -> bool:
    """Whether a rollout completed every prompted task and no other (in any order)."""
    return set(completed) == set(prompted)
