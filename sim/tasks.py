"""The 7 Franka Kitchen tasks and the D4RL success test.

Indices are into the 30-dim observation (``qpos``): ``[0:9]`` robot, ``[9:30]``
objects. A task is complete when the L2 distance between its elements and the
goal is below ``BONUS_THRESH`` (0.3), exactly as D4RL's kitchen does it.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

BONUS_THRESH = 0.3
# A non-prompted object counts as *attempted* once its state moved this far (L2)
# from where the episode started (Task Imprecision, docs/REFERENCE_VALUES.md).
ATTEMPT_EPS = 0.05


@dataclass(frozen=True)
class Task:
    name: str
    indices: tuple[int, ...]
    goal: tuple[float, ...]


TASKS: dict[str, Task] = {
    t.name: t
    for t in (
        Task("bottom burner", (11, 12), (-0.88, -0.01)),
        Task("top burner", (15, 16), (-0.92, -0.01)),
        Task("light switch", (17, 18), (-0.69, -0.05)),
        Task("slide cabinet", (19,), (0.37,)),
        Task("hinge cabinet", (20, 21), (0.0, 1.45)),
        Task("microwave", (22,), (-0.75,)),
        Task("kettle", (23, 24, 25, 26, 27, 28, 29), (-0.23, 0.75, 1.62, 0.99, 0.0, 0.0, -0.06)),
    )
}
TASK_NAMES: tuple[str, ...] = tuple(TASKS)


def parse_tasks(spec: str | Iterable[str]) -> list[str]:
    """Parse ``"microwave,kettle"`` (or a list) into validated, distinct task names."""
    names = [s.strip() for s in spec.split(",")] if isinstance(spec, str) else [s.strip() for s in spec]
    names = [n for n in names if n]
    if not names:
        raise ValueError("no tasks given")
    unknown = [n for n in names if n not in TASKS]
    if unknown:
        raise ValueError(f"unknown task(s) {unknown}; known tasks: {list(TASK_NAMES)}")
    if len(set(names)) != len(names):
        raise ValueError(f"tasks must be distinct, got {names}")
    return names


def task_distance(qpos: np.ndarray, task: str) -> float:
    """L2 distance of ``task``'s elements of a 30-dim state to its goal."""
    t = TASKS[task]
    return float(np.linalg.norm(np.asarray(qpos)[list(t.indices)] - np.asarray(t.goal)))


def is_complete(qpos: np.ndarray, task: str) -> bool:
    return task_distance(qpos, task) < BONUS_THRESH


def completed_tasks(qpos: np.ndarray, tasks: Sequence[str] = TASK_NAMES) -> list[str]:
    """The tasks (in the given order) whose success test holds in ``qpos``."""
    return [t for t in tasks if is_complete(qpos, t)]


def moved_tasks(qpos: np.ndarray, start_qpos: np.ndarray, eps: float = ATTEMPT_EPS) -> list[str]:
    """Tasks whose object moved more than ``eps`` (L2) from ``start_qpos``: the attempted ones."""
    q, q0 = np.asarray(qpos), np.asarray(start_qpos)
    out = []
    for name, t in TASKS.items():
        idx = list(t.indices)
        if name == "kettle":
            idx = idx[:3]  # position only: a kettle that merely wobbles in place is not attempted
        if np.linalg.norm(q[idx] - q0[idx]) > eps:
            out.append(name)
    return out
