"""Prompt following: exact match, prompt-specific recall, the blind ceiling and the null-prompt
control, on hand-made trials and prompt sets whose answers are worked out by hand."""

from __future__ import annotations

import pytest

from sim.compositions import DEFAULT_HOLDOUT, TASKS_PER_EPISODE, all_compositions, training_compositions
from training.evaluation.metrics import exact_match, task_imprecision, task_recall
from training.evaluation.prompting import (
    blind_ceiling,
    null_prompt_summary,
    perfect_following,
    prompt_following,
    prompt_set,
    prompts_per_composition,
    task_steering,
)
from training.evaluation.summary import evaluation_figures, pool_seeds

A = ("microwave", "kettle", "light switch", "slide cabinet")
B = ("kettle", "bottom burner", "top burner", "hinge cabinet")


def trial(index: int, prompt: tuple[str, ...], completed: list[str], seed: int = 0) -> dict:
    """A trial record as ``rhyme policy eval`` writes it."""
    return {
        "prompt_index": index,
        "prompt_tasks": list(prompt),
        "checkpoint": "step_000100.pt",
        "seed": 50_000 + index + seed,
        "completed_tasks": completed,
        "attempted_tasks": completed,
        "steps": 400,
        "recall": task_recall(prompt, completed),
        "imprecision": task_imprecision(prompt, completed),
        "exact": exact_match(prompt, completed),
    }


def test_exact_match_is_every_prompted_task_and_no_other():
    assert exact_match(A, list(reversed(A)))  # order does not matter
    assert not exact_match(A, list(A[:3]))  # one missing
    assert not exact_match(A, [*A, "hinge cabinet"])  # one too many
    assert not exact_match(A, [])


def test_a_policy_that_follows_its_prompts_and_one_that_ignores_them():
    follows = [trial(0, A, list(A)), trial(1, B, list(B))]
    blind = [trial(0, A, list(A)), trial(1, B, list(A))]  # does A whatever the prompt
    f, b = prompt_following(follows), prompt_following(blind)
    # A and B share only the kettle: each rollout scores 1/4 against the other prompt
    assert f["exact_match"] == 1.0 and f["cross_prompt_recall"] == 0.25
    assert f["prompt_specific_recall"] == pytest.approx(0.75)
    # blind: recall (1 + 1/4) / 2 = 0.625; cross (1/4 + 1) / 2 = 0.625; nothing from the prompt
    assert b["exact_match"] == 0.5
    assert b["prompt_specific_recall"] == pytest.approx(0.0)
    # per-trial differences 0.75 and -0.75: sd 1.06, SE 0.75
    assert b["prompt_specific_recall_stderr"] == pytest.approx(0.75)
    assert prompt_following(follows[:1])["prompt_specific_recall"] is None  # one composition


def test_blind_ceiling_on_a_hand_made_prompt_set():
    # Three prompts: A twice, B once. The best fixed composition for recall is A itself
    # (1 + 1 + 1/4) / 3 = 0.75; for exact match A as well, 2/3.
    prompts = [A, A, B]
    ceiling = blind_ceiling(prompts)
    assert ceiling["task_recall"] == pytest.approx(0.75) and ceiling["task_recall_by"] == list(A)
    assert ceiling["exact_match"] == pytest.approx(2 / 3) and ceiling["exact_match_by"] == list(A)
    # Against two disjoint-ish candidates only, the better of them wins.
    only = blind_ceiling([A, B], candidates=[("hinge cabinet", "top burner"), ("microwave", "kettle")])
    assert only["task_recall"] == pytest.approx((2 / 4 + 1 / 4) / 2)
    assert only["exact_match"] == 0.0


def test_the_default_holdout_is_balanced_and_a_blind_policy_cannot_pass_it():
    held = [tuple(c) for c in DEFAULT_HOLDOUT]
    assert len(held) >= 6 and len(set(held)) == len(held)
    assert all(len(c) == TASKS_PER_EPISODE for c in held)
    training_compositions(held)  # raises if an adjacent pair is left uncovered
    firsts = [c[0] for c in held]
    counts = {t: firsts.count(t) for t in set(firsts)}
    assert max(counts.values()) - min(counts.values()) <= 1  # first tasks as even as 4-task starts allow
    assert A in held  # the reference's own test composition
    ceiling = blind_ceiling(held)  # prompts spread evenly: each composition once
    assert ceiling["exact_match"] <= 0.20
    # and no fixed composition does better on recall than this: brute force over all 35
    best = max(sum(task_recall(p, c) for p in held) / len(held) for c in all_compositions())
    assert ceiling["task_recall"] == pytest.approx(best) and best < 0.7


def test_null_prompt_recall_is_against_every_held_out_composition():
    nulls = [
        {**trial(0, A, []), "prompt_tasks": []},
        {**trial(1, A, ["kettle", "microwave"]), "prompt_tasks": []},
    ]
    s = null_prompt_summary(nulls, [A, B])
    # trial 2: 2/4 against A, 1/4 against B -> 0.375; trial 1: 0
    assert s["task_recall"] == pytest.approx(0.1875) and s["tasks_per_trial"] == 1.0 and s["trials"] == 2
    with pytest.raises(ValueError):
        null_prompt_summary([], [A])


def _evaluation(outcomes: list[tuple[tuple[str, ...], list[str]]], seed: int) -> dict:
    trials = [trial(i % 2, p, c, seed) for i, (p, c) in enumerate(outcomes)]
    nulls = [{**trial(0, A, ["microwave"]), "prompt_tasks": []}]
    figures = evaluation_figures(trials, nulls)
    figures["null_prompt"]["per_trial"] = nulls
    return {**figures, "per_trial": trials}


def test_every_figure_of_a_cell_recomputes_from_its_per_trial_records():
    seed0 = _evaluation([(A, list(A)), (B, ["kettle"]), (A, ["microwave"]), (B, list(B))], 0)
    seed1 = _evaluation([(A, list(A)), (B, list(A)), (A, list(A)), (B, list(A))], 1)
    cell = pool_seeds({0: seed0, 1: seed1})
    assert cell["trials"] == 8 and {t["policy_seed"] for t in cell["per_trial"]} == {0, 1}
    for key in ("task_recall", "exact_match", "prompt_specific_recall", "task_imprecision"):
        per_seed = []
        for s in (0, 1):
            rows = [t for t in cell["per_trial"] if t["policy_seed"] == s]
            if key == "prompt_specific_recall":
                per_seed.append(prompt_following(rows)[key])
            else:
                field = {"task_recall": "recall", "exact_match": "exact", "task_imprecision": "imprecision"}[
                    key
                ]
                per_seed.append(sum(float(t[field]) for t in rows) / len(rows))
        assert cell[key] == pytest.approx(sum(per_seed) / 2, abs=1e-12), key
    # seed 0: recall (1 + 1/4 + 1/4 + 1) / 4 = 0.625, exact 0.5; seed 1: recall 0.625, exact 0.5
    assert cell["task_recall"] == pytest.approx(0.625) and cell["exact_match"] == pytest.approx(0.5)
    # seed 1 ignores its prompt: PSR 0; seed 0 follows: PSR = 0.625 - (1/4 + 0 + 1/4 + 1/4) / 4
    assert cell["seeds"][1]["prompt_specific_recall"] == pytest.approx(0.0)
    assert cell["seeds"][0]["prompt_specific_recall"] == pytest.approx(0.625 - 0.1875)
    assert cell["null_prompt"]["task_recall"] == pytest.approx((1 / 4 + 0) / 2)  # microwave: in A, not B
    assert len(cell["null_prompt"]["per_trial"]) == 2


def test_prompt_set_and_counts_come_from_the_records():
    trials = [trial(i, (A, B)[i % 2], []) for i in range(4) for _ in range(3)]  # 3 checkpoints each
    prompts = prompt_set(trials)
    assert prompts == [list(A), list(B), list(A), list(B)]
    assert prompts_per_composition(prompts) == {", ".join(A): 2, ", ".join(B): 2}


def test_perfect_following_is_the_scale_of_prompt_specific_recall():
    # A and B share only the kettle: doing exactly each scores 1 against itself, 1/4 against the other
    assert perfect_following([A, B])["prompt_specific_recall"] == pytest.approx(0.75)
    held = [tuple(c) for c in DEFAULT_HOLDOUT]
    assert 0.4 < perfect_following(held)["prompt_specific_recall"] < 0.6


def test_task_steering_is_done_when_shown_minus_done_when_not():
    """A policy that does microwave exactly when shown, kettle always and the hinge cabinet
    never: steering 1, 0 and 0; a task no trial was prompted with has no steering."""
    trials = [
        trial(0, A, ["microwave", "kettle", "light switch"]),  # A: misses the slide cabinet
        trial(1, A, ["microwave", "kettle", "slide cabinet"]),
        trial(2, B, ["kettle", "bottom burner", "top burner"]),
        trial(3, B, ["kettle", "bottom burner", "light switch"]),
    ]
    steering = task_steering(trials)
    assert list(steering) == [
        "microwave",
        "kettle",
        "bottom burner",
        "top burner",
        "light switch",
        "slide cabinet",
        "hinge cabinet",
    ]
    assert steering["microwave"] == {
        "prompted": 1.0,
        "unprompted": 0.0,
        "steering": 1.0,
        "trials_prompted": 2,
        "trials_unprompted": 2,
    }
    assert steering["kettle"]["steering"] is None and steering["kettle"]["prompted"] == 1.0  # in A and B
    assert steering["top burner"]["steering"] == pytest.approx(0.5)  # B: 1 of 2; A: 0 of 2
    assert steering["light switch"]["steering"] == pytest.approx(0.0)  # A: 1 of 2; B: 1 of 2
    assert steering["slide cabinet"]["steering"] == pytest.approx(0.5)
    assert steering["hinge cabinet"]["steering"] == pytest.approx(0.0)  # never done
