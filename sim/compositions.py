"""Task compositions: which 4-task sequences robot episodes and eval prompts use.

Compositions follow the kitchen's canonical order (as in D4RL's demonstrations): an
opened hinge door or microwave blocks what lies behind it, so tasks behind a door come
first. Held-out compositions never appear in robot training, while every adjacent pair
of tasks in them does (the paper's generalisation test).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence

import numpy as np

from sim.tasks import parse_tasks

CANONICAL_ORDER = (
    "microwave",
    "kettle",
    "bottom burner",
    "top burner",
    "light switch",
    "slide cabinet",
    "hinge cabinet",
)
TASKS_PER_EPISODE = 4
# The default held-out set: six compositions, two starting with each of the microwave and the
# kettle and one with each of the burners (a canonical 4-task composition can start with no
# other task), every task held out 2-4 times, every adjacent pair in at least two training
# compositions, and the reference's own test composition (microwave, kettle, light switch,
# slide cabinet) among them. Against these prompts (spread evenly over the six), the best any
# one fixed composition can do, executed perfectly, is 0.67 task recall and 1/6 exact match
# (training.evaluation.prompting.blind_ceiling): a policy must read its prompt to beat it.
DEFAULT_HOLDOUT = (
    ("microwave", "kettle", "light switch", "slide cabinet"),
    ("microwave", "kettle", "bottom burner", "top burner"),
    ("kettle", "bottom burner", "top burner", "light switch"),
    ("kettle", "bottom burner", "slide cabinet", "hinge cabinet"),
    ("bottom burner", "light switch", "slide cabinet", "hinge cabinet"),
    ("top burner", "light switch", "slide cabinet", "hinge cabinet"),
)

Composition = tuple[str, ...]


def all_compositions(length: int = TASKS_PER_EPISODE) -> list[Composition]:
    """Every ``length``-task subsequence of the canonical order (35 for 4 tasks)."""
    return list(itertools.combinations(CANONICAL_ORDER, length))


def parse_holdout(spec: str | None) -> list[Composition]:
    """``"a,b,c,d;e,f,g,h"`` -> compositions; ``None`` -> the default held-out set."""
    if spec is None:
        return [tuple(c) for c in DEFAULT_HOLDOUT]
    comps = [tuple(parse_tasks(part)) for part in spec.split(";") if part.strip()]
    if not comps:
        raise ValueError("--holdout names no composition")
    for c in comps:
        if len(c) < 2:
            raise ValueError(f"a held-out composition needs at least 2 tasks, got {list(c)}")
    return comps


def adjacent_pairs(comp: Sequence[str]) -> set[tuple[str, str]]:
    return {(comp[i], comp[i + 1]) for i in range(len(comp) - 1)}


def runs_of(comp: Sequence[str], length: int) -> set[Composition]:
    """The contiguous runs of ``length`` tasks in ``comp``."""
    return {tuple(comp[i : i + length]) for i in range(len(comp) - length + 1)}


def short_compositions(
    n: int, rng: np.random.Generator, holdout: Iterable[Composition], max_tasks: int = TASKS_PER_EPISODE - 1
) -> list[Composition]:
    """``n`` compositions of 1..``max_tasks`` tasks, the first task cycling through all 7.

    They put *every* task at the start of an episode (a 4-task canonical composition can only
    start with one of the first four), the rest following in canonical order. A run of 3 or
    more tasks that a held-out composition contains is never drawn, so the held-out
    compositions stay unseen beyond their adjacent pairs.
    """
    held = [tuple(c) for c in holdout]
    out: list[Composition] = []
    for i in range(n):
        first = CANONICAL_ORDER[i % len(CANONICAL_ORDER)]
        rest = list(CANONICAL_ORDER[CANONICAL_ORDER.index(first) + 1 :])
        size = int(rng.integers(1, min(max_tasks, 1 + len(rest)) + 1))
        while True:
            picks = sorted(rng.choice(len(rest), size - 1, replace=False).tolist()) if size > 1 else []
            comp = (first, *(rest[j] for j in picks))
            if size < 3 or not any(comp in runs_of(h, size) for h in held):
                break
            size -= 1  # the run is held out: a shorter one
        out.append(comp)
    return out


def training_compositions(holdout: Iterable[Composition]) -> list[Composition]:
    """All canonical compositions except the held-out ones; checks pair coverage."""
    held = {tuple(c) for c in holdout}
    train = [c for c in all_compositions() if c not in held]
    covered = set().union(*(adjacent_pairs(c) for c in train))
    for c in held:
        missing = adjacent_pairs(c) - covered
        if missing:
            raise ValueError(
                f"held-out composition {list(c)} has adjacent pairs {sorted(missing)} that no "
                "training composition contains; choose compositions in the canonical order "
                f"{list(CANONICAL_ORDER)}"
            )
    if not train:
        raise ValueError("the holdout leaves no composition to train on")
    return train
