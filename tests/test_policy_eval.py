"""Task Recall / Imprecision: the formulas, and the rollout loop that feeds them, on scripted controllers."""

from __future__ import annotations

import numpy as np
import pytest

from sim.expert import run_expert
from training.evaluation.metrics import task_imprecision, task_recall
from training.evaluation.summary import diagnostics, pool_seeds, summarise
from training.policy.env_runner import rollout

TASKS = ["microwave", "kettle", "light switch", "slide cabinet"]


def test_recall_and_imprecision_formulas():
    assert task_recall(TASKS, TASKS) == 1.0
    assert task_recall(TASKS, ["kettle", "hinge cabinet"]) == 0.25
    assert task_recall(TASKS, []) == 0.0
    assert task_imprecision(TASKS, []) == 0.0  # nothing attempted, nothing imprecise
    assert task_imprecision(TASKS, ["kettle", "hinge cabinet"]) == 0.5
    assert task_imprecision(TASKS, ["bottom burner"]) == 1.0
    with pytest.raises(ValueError):
        task_recall([], ["kettle"])
    s = summarise([{"recall": 1.0, "imprecision": 0.0}, {"recall": 0.5, "imprecision": 0.5}])
    assert s == {"task_recall": 0.75, "task_imprecision": 0.25, "trials": 2}


def _replay(actions: np.ndarray, chunk: int = 8):
    starts = iter(range(0, len(actions), chunk))

    def next_chunk(history: np.ndarray) -> np.ndarray:
        assert history.shape[1] == 30 and 1 <= len(history) <= 2
        i = next(starts, None)
        return actions[i : i + chunk] if i is not None else actions[:0]

    return next_chunk


def test_expert_as_a_policy_scores_full_recall_and_no_imprecision():
    """The scripted expert's actions, replayed in chunks through the evaluation's rollout loop."""
    episode, final = run_expert(TASKS, seed=3)
    assert set(final) >= set(TASKS)
    result = rollout(_replay(np.asarray(episode.actions)), seed=3, max_steps=1000)
    assert result.steps == len(episode.actions)
    assert result.actions.shape == (len(episode.actions), 9)
    assert set(result.completed_tasks) == set(TASKS)
    assert task_recall(TASKS, result.completed_tasks) == 1.0
    assert task_imprecision(TASKS, result.attempted_tasks) == 0.0


def test_expert_of_other_tasks_is_imprecise():
    """Prompted for one composition, the robot does another: recall counts only the overlap."""
    done = ["kettle", "bottom burner"]
    episode, _ = run_expert(done, seed=4)
    result = rollout(_replay(np.asarray(episode.actions)), seed=4, max_steps=1000)
    prompted = ["microwave", "kettle"]
    assert task_recall(prompted, result.completed_tasks) == 0.5
    assert task_imprecision(prompted, result.attempted_tasks) == pytest.approx(0.5)


def test_holding_still_completes_nothing():
    def hold(history: np.ndarray) -> np.ndarray:
        return np.repeat(history[-1:, :9], 8, axis=0)

    result = rollout(hold, seed=0, max_steps=40)
    assert result.steps == 40
    assert result.completed_tasks == [] and result.attempted_tasks == []
    assert task_recall(TASKS, result.completed_tasks) == 0.0


def test_diagnostics_separate_reading_the_prompt_from_executing_it():
    trials = [
        {"prompted": ["kettle", "microwave"], "attempted": ["kettle"], "completed": [], "recall": 0.0},
        {
            "prompted": ["kettle", "microwave"],
            "attempted": ["kettle"],
            "completed": ["kettle"],
            "recall": 0.5,
        },
        {
            "prompted": ["microwave", "kettle"],
            "attempted": ["slide cabinet"],
            "completed": ["slide cabinet"],
            "recall": 0.0,
        },
        {"prompted": ["microwave", "kettle"], "attempted": [], "completed": [], "recall": 0.0},
    ]
    d = diagnostics(trials)
    assert d["first_task_attempted"] == 0.5 and d["first_task_completed"] == 0.25
    assert d["tasks_completed_per_trial"] == 0.5
    assert abs(d["task_recall_stderr"] - 0.125) < 1e-12  # sd 0.25 over 4 trials
    # both compositions hold the same two tasks: recall cannot tell the prompts apart
    assert d["cross_prompt_recall"] == 0.125 and d["prompt_specific_recall"] == 0.0


def test_prompt_specific_recall_is_what_reading_the_prompt_adds_over_ignoring_it():
    def trial(prompted: list[str], completed: list[str]) -> dict:
        return {"prompted": prompted, "attempted": completed, "completed": completed}

    a, b = ["kettle", "microwave"], ["kettle", "light switch"]
    follows = [trial(a, a), trial(b, b)]  # does what each prompt shows
    blind = [trial(a, ["kettle", "microwave"]), trial(b, ["kettle", "microwave"])]  # always the same
    for trials in (follows, blind):
        for t in trials:
            t["recall"] = task_recall(t["prompted"], t["completed"])
    d_follow, d_blind = diagnostics(follows), diagnostics(blind)
    assert d_follow["cross_prompt_recall"] == 0.5 and d_follow["prompt_specific_recall"] == 0.5
    # 0.75 recall, all of it from the kettle the two prompts share
    assert d_blind["cross_prompt_recall"] == 0.75 and d_blind["prompt_specific_recall"] == 0.0
    assert diagnostics(follows[:1])["prompt_specific_recall"] is None  # one composition


def test_pooling_seeds_reports_the_spread_between_seeds_not_between_trials():
    def evaluation(recalls: list[float]) -> dict:
        trials = [
            {"prompted": ["kettle"], "attempted": ["kettle"] * (r > 0), "completed": ["kettle"] * (r > 0)}
            | {"recall": r, "imprecision": 0.0}
            for r in recalls
        ]
        return {**summarise(trials), "per_trial": trials}

    cell = pool_seeds({0: evaluation([1, 1, 0, 0]), 2: evaluation([1, 1, 1, 1]), 1: evaluation([0, 0, 0, 1])})
    assert [s["seed"] for s in cell["seeds"]] == [0, 1, 2]
    assert cell["task_recall"] == pytest.approx(7 / 12) and cell["trials"] == 12
    # seed recalls 0.5, 0.25, 1.0: sd 0.382, over sqrt(3) seeds
    assert cell["task_recall_seed_stderr"] == pytest.approx(np.std([0.5, 0.25, 1.0], ddof=1) / 3**0.5)
    assert cell["diagnostics"]["first_task_completed"] == pytest.approx(7 / 12)  # every trial pooled
    assert cell["seeds"][1]["task_recall_stderr"] == pytest.approx(0.25)  # seed 1 over its 4 trials
    one = pool_seeds({0: evaluation([1, 0])})
    assert one["task_recall_seed_stderr"] is None and one["task_recall"] == 0.5
    with pytest.raises(ValueError, match="no evaluations"):
        pool_seeds({})
