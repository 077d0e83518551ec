"""Prompt following: does the robot do what the video shows?

Task recall alone cannot tell. Every composition is 4 of the kitchen's 7 tasks, so any 4
tasks share 4 x 4 / 7 = 2.3 of them with a prompt on average: a policy that ignores its
prompt and executes one composition well scores most of that recall. The figures here are
what a policy earns by *reading* its prompt, all recomputable from per-trial records
(``prompt_tasks``, ``completed_tasks``; older records' ``prompted`` / ``completed`` are read
too):

* ``exact_match`` = mean_i [set(completed_i) == set(prompt_i)]: the share of trials that did
  every prompted task and no other;
* ``cross_prompt_recall`` = mean_i mean_{c in C, c != p_i} recall(c, completed_i), where C is
  the set of compositions the evaluation prompted: the recall the same rollouts would score
  had they been prompted with another held-out composition, i.e. had the prompt been ignored;
* ``prompt_specific_recall`` = task recall - cross_prompt_recall (0: the prompt was ignored);
* the **blind ceiling** of a prompt set P: max over the 35 canonical compositions c of
  mean_{p in P} recall(p, c) (and likewise exact match), the best any one fixed behaviour,
  executed perfectly, can score without looking at the prompt;
* **task steering**, per task k: P(k completed | k in prompt) - P(k completed | k not in
  prompt), over the trials: how far the video moves that one task (1: done exactly when
  shown; 0: done, or not, whatever the video; a task the policy always does scores 0 however
  well it executes it);
* the **null-prompt control**: the same checkpoints prompted with a video that shows no task
  (a still frame of the start state in the demonstrator's embodiment); a null trial's recall
  is its mean recall over C, and ``tasks_per_trial`` how much it does unprompted.

Each figure comes with its standard error over trials, s / sqrt(n) (trials that share a
prompt or a checkpoint are correlated, so this understates the spread between retrainings:
``pool_seeds`` adds the spread over policy seeds).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping, Sequence

from sim.compositions import CANONICAL_ORDER, Composition, all_compositions
from training.evaluation.metrics import exact_match, task_recall


def prompt_tasks(trial: Mapping) -> list[str]:
    """The tasks a trial's prompt showed (``prompted`` in records written before 2026-12-23)."""
    return list(trial["prompt_tasks"] if "prompt_tasks" in trial else trial["prompted"])


def completed_tasks(trial: Mapping) -> list[str]:
    """The tasks a trial's rollout completed, in order (``completed`` in older records)."""
    return list(trial["completed_tasks"] if "completed_tasks" in trial else trial["completed"])


def attempted_tasks(trial: Mapping) -> list[str]:
    return list(trial["attempted_tasks"] if "attempted_tasks" in trial else trial["attempted"])


def mean_and_stderr(values: Sequence[float]) -> tuple[float, float]:
    """Mean and its standard error s / sqrt(n) (0 for one value)."""
    n = len(values)
    if n == 0:
        raise ValueError("no values to average")
    mean = sum(values) / n
    var = sum((v - mean) ** 2 for v in values) / (n - 1) if n > 1 else 0.0
    return mean, (var / n) ** 0.5


def compositions_of(trials: Iterable[Mapping]) -> list[Composition]:
    """The distinct compositions the trials were prompted with, sorted."""
    return sorted({tuple(prompt_tasks(t)) for t in trials})


def cross_recall(completed: Iterable[str], compositions: Sequence[Composition]) -> float:
    """Mean recall of one rollout's ``completed`` tasks against each of ``compositions``."""
    done = list(completed)
    return sum(task_recall(c, done) for c in compositions) / len(compositions)


def prompt_following(trials: Sequence[Mapping]) -> dict[str, float | None]:
    """``exact_match``, ``cross_prompt_recall``, ``prompt_specific_recall`` and their standard
    errors over trials (the prompt-specific figures None with fewer than two compositions)."""
    if not trials:
        raise ValueError("no trials to summarise")
    exact = [float(exact_match(prompt_tasks(t), completed_tasks(t))) for t in trials]
    exact_mean, exact_se = mean_and_stderr(exact)
    out: dict[str, float | None] = {"exact_match": exact_mean, "exact_match_stderr": exact_se}
    comps = compositions_of(trials)
    if len(comps) < 2:
        return {
            **out,
            "cross_prompt_recall": None,
            "prompt_specific_recall": None,
            "prompt_specific_recall_stderr": None,
        }
    cross, specific = [], []
    for t in trials:
        own = tuple(prompt_tasks(t))
        c = cross_recall(completed_tasks(t), [k for k in comps if k != own])
        cross.append(c)
        specific.append(task_recall(own, completed_tasks(t)) - c)
    psr, psr_se = mean_and_stderr(specific)
    return {
        **out,
        "cross_prompt_recall": sum(cross) / len(cross),
        "prompt_specific_recall": psr,
        "prompt_specific_recall_stderr": psr_se,
    }


def blind_ceiling(
    prompts: Sequence[Sequence[str]], candidates: Sequence[Composition] | None = None
) -> dict[str, object]:
    """The best task recall and exact match one fixed composition scores on ``prompts``.

    ``candidates`` defaults to the 35 canonical 4-task compositions. Returns
    ``{"task_recall", "exact_match", "task_recall_by", "exact_match_by"}``, the ``_by`` keys
    naming a composition that reaches each maximum (the first in canonical order).
    """
    if not prompts:
        raise ValueError("no prompts")
    pool = list(candidates) if candidates is not None else all_compositions()
    n = len(prompts)
    recall = [(sum(task_recall(p, c) for p in prompts) / n, c) for c in pool]
    exact = [(sum(exact_match(p, c) for p in prompts) / n, c) for c in pool]
    best_recall = max(recall, key=lambda rc: rc[0])
    best_exact = max(exact, key=lambda ec: ec[0])
    return {
        "task_recall": best_recall[0],
        "exact_match": best_exact[0],
        "task_recall_by": list(best_recall[1]),
        "exact_match_by": list(best_exact[1]),
    }


def perfect_following(prompts: Sequence[Sequence[str]]) -> dict[str, float | None]:
    """The figures of a policy that does exactly what each prompt shows: task recall 1, exact
    match 1, and the largest prompt-specific recall these prompts allow (1 minus the mean
    overlap of a composition with the other held-out ones): the scale the other figures sit on."""
    trials = [{"prompt_tasks": list(p), "completed_tasks": list(p)} for p in prompts]
    follow = prompt_following(trials)
    return {
        "task_recall": 1.0,
        "exact_match": 1.0,
        "prompt_specific_recall": follow["prompt_specific_recall"],
    }


def prompt_set(trials: Iterable[Mapping]) -> list[list[str]]:
    """Each distinct prompt of an evaluation once (by ``prompt_index``), in index order: the
    prompt set a blind ceiling is computed over (checkpoints repeat it)."""
    seen: dict[int, list[str]] = {}
    for t in trials:
        seen.setdefault(int(t["prompt_index"]), prompt_tasks(t))
    return [seen[k] for k in sorted(seen)]


def prompts_per_composition(prompts: Iterable[Sequence[str]]) -> dict[str, int]:
    """``{"a, b, c, d": count}`` over a prompt set."""
    return {", ".join(c): k for c, k in sorted(Counter(tuple(p) for p in prompts).items())}


def null_prompt_summary(null_trials: Sequence[Mapping], compositions: Sequence[Composition]) -> dict:
    """The null-prompt control over its trials: ``task_recall`` (each trial's mean recall over
    the held-out ``compositions``, averaged), its standard error, ``tasks_per_trial`` (tasks
    completed, any) and ``trials``."""
    if not null_trials:
        raise ValueError("no null-prompt trials")
    if not compositions:
        raise ValueError("no held-out compositions to score the null prompt against")
    recall, se = mean_and_stderr([cross_recall(completed_tasks(t), compositions) for t in null_trials])
    return {
        "task_recall": recall,
        "task_recall_stderr": se,
        "tasks_per_trial": sum(len(completed_tasks(t)) for t in null_trials) / len(null_trials),
        "trials": len(null_trials),
    }


def task_steering(trials: Sequence[Mapping]) -> dict[str, dict[str, float | int | None]]:
    """Per task, in the canonical order: ``prompted`` = P(completed | in the prompt),
    ``unprompted`` = P(completed | not in it), ``steering`` = their difference, and the trial
    counts behind each (a side without trials gives None)."""
    out: dict[str, dict[str, float | int | None]] = {}
    for task in CANONICAL_ORDER:
        shown = [task in completed_tasks(t) for t in trials if task in prompt_tasks(t)]
        hidden = [task in completed_tasks(t) for t in trials if task not in prompt_tasks(t)]
        prompted = sum(shown) / len(shown) if shown else None
        unprompted = sum(hidden) / len(hidden) if hidden else None
        steering = prompted - unprompted if prompted is not None and unprompted is not None else None
        out[task] = {
            "prompted": prompted,
            "unprompted": unprompted,
            "steering": steering,
            "trials_prompted": len(shown),
            "trials_unprompted": len(hidden),
        }
    return out
