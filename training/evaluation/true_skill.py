"""The skill the alignment transformer *should* predict, given directly: the controller alone.

Task Recall through a prompt measures two things at once: whether the skill transformer
(SAT) reads the prompt, and whether the head can then execute the skill. To measure the
head alone, the evaluation replaces the SAT by an oracle that reads the prompt perfectly:

* the **current task** is the first task of the composition not yet completed in this
  rollout (the oracle is told the composition and watches the success test);
* the **true skill** for an observation ``o`` and a task ``k`` is the robot embedding
  ``z_t`` of a *reference video* of the task, at the frame ``t`` of its task-``k`` segment
  whose state is nearest to ``o`` (the mean of the ``neighbours`` nearest, renormalised):
  what the video shows the robot doing from where it now is. That is the SAT's target when
  the prompt is a robot video of the composition, so the 4-task trials use their prompt
  video (a held-out robot video, with its states) as the reference, and the single-task
  trials use the training episodes that start with the task from the standard start
  (their first segment; all the task's training frames when there are none).

"Nearest" is the Euclidean distance over the robot's joints, their one-step change and the
task's own object joints, each standardised over the reference frames (the other objects
say which tasks came before, which the skill does not depend on). A skill from the
reference's future is what tells the head where to go at a transition: the embedding of
a window ``t .. t + slide`` already shows which object the arm is heading for, while the
current observation alone does not.

``rollout`` of ``training.policy.runner`` drives the kitchen with ``TrueSkillController``
as it does with a prompt session.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import torch

from sim.tasks import TASKS, is_complete
from training.policy.runner import PolicyRunner

ROBOT = slice(0, 9)
# (states [T, 30], embeddings [T, D], segments [(task, start, end)]) of one reference video
Reference = tuple[np.ndarray, np.ndarray, list[tuple[str, int, int]]]


def _key_dims(task: str) -> list[int]:
    return list(range(9)) + list(TASKS[task].indices)


def _keys(states: np.ndarray, task: str) -> np.ndarray:
    """``[T, 30]`` consecutive states -> keys ``[T, 18 + |task|]`` (velocity 0 at the first)."""
    diff = np.diff(states[:, ROBOT], axis=0, prepend=states[:1, ROBOT])
    return np.concatenate([states[:, _key_dims(task)], diff], axis=1)


@dataclass
class SkillOracle:
    keys: dict[str, np.ndarray]  # task -> standardised keys [N_k, F_k]
    skills: dict[str, np.ndarray]  # task -> z [N_k, D]
    mean: dict[str, np.ndarray] = field(default_factory=dict)
    std: dict[str, np.ndarray] = field(default_factory=dict)
    neighbours: int = 4

    @classmethod
    def from_references(cls, references: Iterable[Reference], neighbours: int = 4) -> SkillOracle:
        """Index every labelled frame of the reference videos, task by task."""
        raw_keys: dict[str, list[np.ndarray]] = {}
        raw_z: dict[str, list[np.ndarray]] = {}
        for states, z, segments in references:
            states = np.asarray(states, dtype=np.float64)
            for task, start, end in segments:
                raw_keys.setdefault(task, []).append(_keys(states, task)[start:end])
                raw_z.setdefault(task, []).append(np.asarray(z[start:end], dtype=np.float32))
        oracle = cls({}, {}, neighbours=neighbours)
        for task, parts in raw_keys.items():
            k = np.concatenate(parts)
            if not len(k):
                continue
            oracle.mean[task], oracle.std[task] = k.mean(0), np.maximum(k.std(0), 1e-3)
            oracle.keys[task] = ((k - oracle.mean[task]) / oracle.std[task]).astype(np.float32)
            oracle.skills[task] = np.concatenate(raw_z[task])
        if not oracle.keys:
            raise ValueError("no labelled reference frames for the skill oracle")
        return oracle

    def skill(self, history: np.ndarray, task: str) -> np.ndarray:
        """Unit skill ``[D]`` for the newest observation of ``history [k, 30]`` doing ``task``."""
        if task not in self.keys:
            raise ValueError(f"the reference videos never do {task!r}")
        q = _keys(np.asarray(history, dtype=np.float64)[-2:], task)[-1]
        d = np.square(self.keys[task] - (q - self.mean[task]) / self.std[task]).sum(1)
        n = min(self.neighbours, len(d))
        near = np.argpartition(d, n - 1)[:n]
        z = self.skills[task][near].mean(0)
        return (z / max(np.linalg.norm(z), 1e-12)).astype(np.float32)


class ReferenceTracker:
    """The skill of one reference video, followed forwards in time.

    For the current task ``k`` it keeps a pointer into the reference's task-``k`` segment,
    starting at the segment's first frame when ``k`` becomes current; each call looks at the
    next ``lookahead`` frames from the pointer, moves the pointer to the one whose state is
    nearest to the observation (``SkillOracle``'s distance) and returns its ``z``. Never
    looking back keeps the skill on the reference's course at a transition, where an
    unordered nearest-state lookup cannot tell "leaving the kettle for the light switch"
    from "arriving at the kettle".
    """

    def __init__(self, reference: Reference, lookahead: int = 16) -> None:
        states, z, segments = reference
        self.states = np.asarray(states, dtype=np.float64)
        self.z = np.asarray(z, dtype=np.float32)
        self.segments = {task: (s, e) for task, s, e in segments if e > s}
        self.lookahead = lookahead
        self.task: str | None = None
        self.pointer = 0
        self._keys: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def _task_keys(self, task: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if task not in self._keys:
            s, e = self.segments[task]
            k = _keys(self.states, task)
            mean, std = k[s:e].mean(0), np.maximum(k[s:e].std(0), 1e-3)
            self._keys[task] = ((k - mean) / std, mean, std)
        return self._keys[task]

    def skill(self, history: np.ndarray, task: str) -> np.ndarray:
        if task not in self.segments:
            raise ValueError(f"the reference video never does {task!r}")
        start, end = self.segments[task]
        if task != self.task:
            self.task, self.pointer = task, start
        keys, mean, std = self._task_keys(task)
        q = (_keys(np.asarray(history, dtype=np.float64)[-2:], task)[-1] - mean) / std
        window = slice(self.pointer, min(end, self.pointer + self.lookahead))
        self.pointer = window.start + int(np.square(keys[window] - q).sum(1).argmin())
        return self.z[self.pointer].copy()


def nearest_reference(references: list[Reference], task: str, start_state: np.ndarray) -> Reference:
    """The reference whose ``task`` segment starts nearest (``SkillOracle``'s keys) to ``start_state``."""

    def gap(ref: Reference) -> float:
        states, _, segs = ref
        first = next(s for t, s, _ in segs if t == task)
        a = _keys(np.asarray(states, dtype=np.float64)[first : first + 1], task)[0]
        b = _keys(np.asarray(start_state, dtype=np.float64)[None], task)[0]
        return float(np.square(a - b).sum())

    return min((r for r in references if any(t == task for t, _, _ in r[2])), key=gap)


class StartMatchedTracker:
    """A ``ReferenceTracker`` over whichever of several references starts nearest to the rollout."""

    def __init__(self, references: list[Reference], lookahead: int = 16) -> None:
        self.references, self.lookahead = references, lookahead
        self.tracker: ReferenceTracker | None = None

    def skill(self, history: np.ndarray, task: str) -> np.ndarray:
        if self.tracker is None:
            ref = nearest_reference(self.references, task, np.asarray(history)[-1])
            self.tracker = ReferenceTracker(ref, self.lookahead)
        return self.tracker.skill(history, task)


def single_task_references(episodes: list[Reference], task: str) -> list[Reference]:
    """First segments of the episodes that start with ``task`` (all of its segments if none do)."""
    starts = [(s, z, segs[:1]) for s, z, segs in episodes if segs and segs[0][0] == task]
    if starts:
        return starts
    return [(s, z, [seg for seg in segs if seg[0] == task]) for s, z, segs in episodes]


class TrueSkillController:
    """``next_chunk(history)`` for ``rollout``: the policy's head on the oracle's skill.

    Returns an empty chunk (the rollout ends) once every task of the composition is done.
    """

    def __init__(self, runner: PolicyRunner, oracle, tasks: list[str], seed: int = 0) -> None:
        """``oracle``: anything with ``skill(history, task) -> z`` (``SkillOracle``, a tracker)."""
        self.runner, self.oracle, self.tasks = runner, oracle, list(tasks)
        self.done: set[str] = set()
        self.generator = torch.Generator().manual_seed(seed)

    def current_task(self, obs: np.ndarray) -> str | None:
        self.done |= {t for t in self.tasks if is_complete(obs, t)}
        return next((t for t in self.tasks if t not in self.done), None)

    def __call__(self, history: np.ndarray) -> np.ndarray:
        cfg = self.runner.cfg
        task = self.current_task(history[-1])
        if task is None:
            return np.zeros((0, cfg.action_dim), dtype=np.float32)
        hist = np.asarray(history, dtype=np.float32)
        pad = np.repeat(hist[:1], max(0, cfg.obs_horizon - len(hist)), axis=0)  # as in training
        hist = np.concatenate([pad, hist])[-cfg.obs_horizon :]
        z = torch.from_numpy(self.oracle.skill(hist, task))[None]
        with self.runner.lock:
            actions = self.runner.model.act_with_skill(torch.from_numpy(hist)[None], z, self.generator)
        return actions[0, : cfg.action_horizon].numpy()
