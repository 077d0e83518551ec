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
    * ``per_task_completion``: for each prompted task, the share of its trials that did it;
    * ``cross_prompt_recall``: the recall each rollout would score against the *other*
      compositions prompted in the evaluation (mean over them), i.e. the recall of the same
      behaviour had the prompt been ignored. Held-out compositions share tasks, so this floor
      is far above 0; ``prompt_specific_recall`` = task recall - cross_prompt_recall is what
      reading the prompt bought (None with fewer than two compositions).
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
        **prompt_specificity(trials),
    }


def prompt_specificity(trials: list[dict]) -> dict[str, float | None]:
    """``cross_prompt_recall`` and ``prompt_specific_recall`` of ``diagnostics``."""
    compositions = sorted({tuple(t["prompted"]) for t in trials})
    if len(compositions) < 2:
        return {"cross_prompt_recall": None, "prompt_specific_recall": None}
    cross = []
    for t in trials:
        others = [c for c in compositions if c != tuple(t["prompted"])]
        cross.append(sum(task_recall(c, t["completed"]) for c in others) / len(others))
    mean_cross = sum(cross) / len(cross)
    mean_own = sum(t["recall"] for t in trials) / len(trials)
    return {"cross_prompt_recall": mean_cross, "prompt_specific_recall": mean_own - mean_cross}


def pool_seeds(evaluations: dict[int, dict]) -> dict:
    """One results-table cell from its evaluations, one per policy seed: ``{seed: result}``,
    each result with ``task_recall``, ``task_imprecision``, ``trials`` and ``per_trial``.

    For k seeds with recalls r_1..r_k:

    * ``task_recall`` = mean_i r_i and ``task_imprecision`` likewise (every seed weighs the
      same, whatever its trial count);
    * ``task_recall_seed_stderr`` = s / sqrt(k), s the sample standard deviation of the r_i
      (None for one seed). This is the spread a comparison of training modes has to beat:
      retraining a policy with another seed moves its recall by more than the standard error
      over its trials says;
    * ``diagnostics`` pool every trial of every seed;
    * ``seeds`` keeps each seed's recall, imprecision, trials and standard error over trials.
    """
    if not evaluations:
        raise ValueError("no evaluations to pool")
    seeds = sorted(evaluations)
    per_seed_diagnostics = [_trial_diagnostics(evaluations[s]) for s in seeds]
    per_seed = [
        {
            "seed": s,
            **{k: evaluations[s][k] for k in ("task_recall", "task_imprecision", "trials")},
            "task_recall_stderr": d["task_recall_stderr"],
        }
        for s, d in zip(seeds, per_seed_diagnostics, strict=True)
    ]
    k = len(seeds)
    recalls = [p["task_recall"] for p in per_seed]
    mean = sum(recalls) / k
    seed_se = (sum((r - mean) ** 2 for r in recalls) / (k - 1) / k) ** 0.5 if k > 1 else None
    pooled = (
        per_seed_diagnostics[0]
        if k == 1
        else diagnostics([t for s in seeds for t in evaluations[s]["per_trial"]])
    )
    return {
        "task_recall": mean,
        "task_imprecision": sum(p["task_imprecision"] for p in per_seed) / k,
        "trials": sum(p["trials"] for p in per_seed),
        "task_recall_seed_stderr": seed_se,
        "diagnostics": pooled,
        "seeds": per_seed,
    }


def _trial_diagnostics(result: dict) -> dict:
    """Recomputed from the trials where the result keeps them (older results lack newer keys)."""
    return diagnostics(result["per_trial"]) if result.get("per_trial") else result["diagnostics"]
