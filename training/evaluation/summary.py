"""Summaries over trials (one evaluation) and over policy seeds (one results-table cell).

A trial record (``training.evaluation.evaluate``) carries ``prompt_index``, ``prompt_tasks``,
``checkpoint``, ``seed`` (the rollout's), ``completed_tasks`` (in order), ``attempted_tasks``,
``steps``, and its ``recall`` / ``imprecision``; every figure here is recomputed from such
records. The headline figures of an evaluation (``evaluation_figures``):

    task_recall, task_imprecision, trials           the paper's metrics (means over trials)
    prompt_specific_recall, exact_match             prompt following (training.evaluation.prompting)
    *_stderr                                        standard error over trials
    null_prompt {task_recall, tasks_per_trial, ...} the control: the same checkpoints, a video of no task
    blind_ceiling {task_recall, exact_match, ...}   the best a policy ignoring the prompts can score
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from training.evaluation.prompting import (
    attempted_tasks,
    blind_ceiling,
    completed_tasks,
    compositions_of,
    mean_and_stderr,
    null_prompt_summary,
    prompt_following,
    prompt_set,
    prompt_tasks,
)

# The figures a cell pools over policy seeds (mean over seeds, SE over seeds).
POOLED = ("task_recall", "task_imprecision", "prompt_specific_recall", "exact_match")


def summarise(trials: Sequence[Mapping]) -> dict:
    """Mean recall and imprecision over trials (each with ``recall`` and ``imprecision``)."""
    if not trials:
        raise ValueError("no trials to summarise")
    n = len(trials)
    return {
        "task_recall": sum(t["recall"] for t in trials) / n,
        "task_imprecision": sum(t["imprecision"] for t in trials) / n,
        "trials": n,
    }


def per_task_completion(trials: Sequence[Mapping]) -> dict[str, float]:
    """For each task that some prompt shows: the share of those trials that completed it."""
    shown: dict[str, int] = {}
    done: dict[str, int] = {}
    for t in trials:
        completed = completed_tasks(t)
        for task in prompt_tasks(t):
            shown[task] = shown.get(task, 0) + 1
            done[task] = done.get(task, 0) + int(task in completed)
    return {task: round(done[task] / n, 4) for task, n in sorted(shown.items())}


def diagnostics(trials: Sequence[Mapping]) -> dict:
    """What the two metrics hide, over trials.

    * ``first_task_attempted`` / ``first_task_completed``: share of rollouts that moved / finished
      the prompt's first task, i.e. whether the policy read the prompt at all, apart from
      whether it could then execute it;
    * ``tasks_completed_per_trial``: any task, prompted or not;
    * ``task_recall_stderr``: standard error of the mean recall over trials;
    * ``per_task_completion``: for each prompted task, the share of its trials that did it;
    * ``cross_prompt_recall`` / ``prompt_specific_recall`` / ``exact_match`` (+ standard
      errors): ``training.evaluation.prompting.prompt_following``.
    """
    if not trials:
        raise ValueError("no trials to summarise")
    n = len(trials)
    _, recall_se = mean_and_stderr([t["recall"] for t in trials])
    return {
        "first_task_attempted": sum(prompt_tasks(t)[0] in attempted_tasks(t) for t in trials) / n,
        "first_task_completed": sum(prompt_tasks(t)[0] in completed_tasks(t) for t in trials) / n,
        "tasks_completed_per_trial": sum(len(completed_tasks(t)) for t in trials) / n,
        "task_recall_stderr": recall_se,
        "per_task_completion": per_task_completion(trials),
        **prompt_following(trials),
    }


def evaluation_figures(trials: Sequence[Mapping], null_trials: Sequence[Mapping] = ()) -> dict:
    """The headline figures of one evaluation (module docstring), from its trial records and
    those of its null-prompt control (``null_prompt`` None without them)."""
    follow = prompt_following(trials)
    _, recall_se = mean_and_stderr([t["recall"] for t in trials])
    out = {
        **summarise(trials),
        "task_recall_stderr": recall_se,
        **{k: follow[k] for k in ("prompt_specific_recall", "prompt_specific_recall_stderr")},
        **{k: follow[k] for k in ("exact_match", "exact_match_stderr")},
        "null_prompt": null_prompt_summary(null_trials, compositions_of(trials)) if null_trials else None,
    }
    if all("prompt_index" in t for t in trials):
        out["blind_ceiling"] = blind_ceiling(prompt_set(trials))
    return out


def pool_seeds(evaluations: dict[int, dict]) -> dict:
    """One results-table cell from its evaluations, one per policy seed: ``{seed: result}``,
    each result with ``per_trial`` (and, where run, ``null_prompt.per_trial``).

    For k seeds with per-seed means x_1..x_k of a figure in ``POOLED``:

    * the cell's figure is mean_i x_i (every seed weighs the same, whatever its trial count);
    * ``<figure>_seed_stderr`` = s / sqrt(k), s the sample standard deviation of the x_i (None
      for one seed): the spread a comparison of training modes has to beat, since retraining a
      policy with another seed moves it by more than the standard error over its trials says;
    * ``<figure>_stderr``: over every trial of every seed;
    * ``null_prompt``: its recall and tasks per trial averaged over seeds likewise;
    * ``per_trial`` holds every seed's trials, each marked with its ``policy_seed``, so every
      figure recomputes from the cell alone; ``seeds`` keeps each seed's figures.
    """
    if not evaluations:
        raise ValueError("no evaluations to pool")
    seeds = sorted(evaluations)
    trials = {s: _trials(evaluations[s]) for s in seeds}
    nulls = {s: _null_trials(evaluations[s]) for s in seeds}
    per_seed = [{"seed": s, **evaluation_figures(trials[s], nulls[s])} for s in seeds]
    k = len(seeds)
    cell: dict = {}
    for key in POOLED:
        values = [p[key] for p in per_seed]
        if any(v is None for v in values):
            cell[key], cell[f"{key}_seed_stderr"] = None, None
            continue
        mean, se = mean_and_stderr(values)
        cell[key], cell[f"{key}_seed_stderr"] = mean, se if k > 1 else None
    every = [{**t, "policy_seed": s} for s in seeds for t in trials[s]]
    every_null = [{**t, "policy_seed": s} for s in seeds for t in nulls[s]]
    pooled = diagnostics(every)
    cell["task_recall_stderr"] = pooled["task_recall_stderr"]
    cell["prompt_specific_recall_stderr"] = pooled["prompt_specific_recall_stderr"]
    cell["exact_match_stderr"] = pooled["exact_match_stderr"]
    cell["trials"] = len(every)
    cell["null_prompt"] = _pool_null(per_seed, every_null)
    cell["diagnostics"] = pooled
    cell["seeds"] = [
        {key: p[key] for key in ("seed", *POOLED, "trials", "task_recall_stderr") if key in p}
        for p in per_seed
    ]
    cell["per_trial"] = every
    return cell


def _pool_null(per_seed: list[dict], every_null: list[dict]) -> dict | None:
    if any(p["null_prompt"] is None for p in per_seed):
        return None
    k = len(per_seed)
    return {
        "task_recall": sum(p["null_prompt"]["task_recall"] for p in per_seed) / k,
        "tasks_per_trial": sum(p["null_prompt"]["tasks_per_trial"] for p in per_seed) / k,
        "trials": len(every_null),
        "per_trial": every_null,
    }


def _trials(result: dict) -> list[dict]:
    if not result.get("per_trial"):
        raise ValueError(
            "an evaluation without per-trial records cannot be pooled; rerun `rhyme policy eval`"
        )
    return result["per_trial"]


def _null_trials(result: dict) -> list[dict]:
    null = result.get("null_prompt") or {}
    return list(null.get("per_trial") or ())


def headline(result: dict) -> dict:
    """An evaluation's headline figures without its per-trial records (``rhyme policy eval --json``)."""
    keys = (
        "task_recall",
        "task_recall_stderr",
        "task_imprecision",
        "prompt_specific_recall",
        "prompt_specific_recall_stderr",
        "exact_match",
        "exact_match_stderr",
        "trials",
        "blind_ceiling",
    )
    summary = {k: result.get(k) for k in keys}
    null = result.get("null_prompt")
    summary["null_prompt"] = None if null is None else {k: v for k, v in null.items() if k != "per_trial"}
    return summary


def headline_text(demonstrator: str, s: dict) -> str:
    """``headline``'s figures in three lines (percentages ± standard errors over trials)."""

    def pct(key: str) -> str:
        value, se = s.get(key), s.get(f"{key}_stderr")
        return "-" if value is None else f"{value:.1%}" + (f" ± {se:.1%}" if se is not None else "")

    lines = [
        f"{demonstrator} ({s['trials']} trials): prompt-specific recall {pct('prompt_specific_recall')}, "
        f"exact match {pct('exact_match')}, task recall {pct('task_recall')}, "
        f"task imprecision {s['task_imprecision']:.1%}"
    ]
    if s.get("null_prompt"):
        n = s["null_prompt"]
        lines.append(
            f"  null prompt ({n['trials']} trials): task recall {n['task_recall']:.1%}, "
            f"{n['tasks_per_trial']:.2f} tasks per trial"
        )
    if s.get("blind_ceiling"):
        b = s["blind_ceiling"]
        lines.append(
            f"  blind ceiling of these prompts: task recall {b['task_recall']:.1%}, exact match {b['exact_match']:.1%}"
        )
    return "\n".join(lines)
