"""The skill the alignment transformer *should* predict, given directly: the controller alone.

Task Recall through a prompt measures two things at once: whether the skill transformer
(SAT) reads the prompt, and whether the head can then execute the skill. To measure the
head alone, the evaluation replaces the SAT by an oracle with perfect task inference:

* the **current task** is the first task of the composition whose success test has not
  yet held in this rollout (the oracle is told the composition and watches the test);
* the **true skill** for an observation ``o`` and a task ``k`` is what the SAT is trained to
  output when a robot video is the prompt: that video's own skill target at the moment
  matching ``o``, i.e. ``z_{t' + lookahead}`` of its frame ``t'`` nearest to ``o`` among the
  frames where ``k`` is the current task. "Nearest" is the Euclidean distance over the
  robot's joints, their one-step change and the task's own object joints, each
  standardised over those frames; "current" follows the same success test as the rollout
  (``progress_segments``), not the recorded segments, which end when the expert moves on
  (for the kettle often 60 steps after its test holds). The video: for a held-out
  composition, its robot eval video; for a task alone, the training robot episodes that
  start with it (``training/evaluation/skill_trials.py``).

Measured alternatives (docs/BENCHMARKS.md, "Policy heads"): the mean over the 8 nearest
training frames of the task, or frames labelled by the recorded segments, gave lower
recall than the SAT itself. ``rollout`` of ``training.policy.runner`` drives the kitchen
with ``TrueSkillController`` as it does with a prompt session.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import torch

from sim.tasks import TASKS, is_complete
from training.policy.runner import PolicyRunner

ROBOT = slice(0, 9)
# (states [T, 30], embeddings [T, D], segments [(task, start, end)]) of one reference video
Reference = tuple[np.ndarray, np.ndarray, list[tuple[str, int, int]]]


def advance(done: set[str], tasks: list[str], qpos: np.ndarray) -> str | None:
    """The current task at ``qpos``: the first of ``tasks`` not in ``done``, once ``done`` has
    taken every task whose success test holds there (a task stays done once it was)."""
    done |= {t for t in tasks if is_complete(qpos, t)}
    return next((t for t in tasks if t not in done), None)


def progress_segments(states: np.ndarray, tasks: Iterable[str]) -> list[tuple[str, int, int]]:
    """``[(task, start, end)]``: the frames where ``task`` is the current one by the success test.

    The rule is ``advance``, the one ``TrueSkillController`` applies during a rollout, so the
    oracle's frames of a task are the ones where a rollout would be asking for it. (A
    recorded segment ends when the expert moves on, which can be well after the test holds.)
    """
    tasks, done = list(tasks), set()
    segments, start = [], 0
    for task, run in itertools.groupby(advance(done, tasks, q) for q in states):
        end = start + sum(1 for _ in run)
        if task is not None:
            segments.append((task, start, end))
        start = end
    return segments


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
    neighbours: int = 1

    @classmethod
    def from_references(cls, references: Iterable[Reference], neighbours: int = 1) -> SkillOracle:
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


class TrueSkillController:
    """``next_chunk(history)`` for ``rollout``: the policy's head on the oracle's skill.

    Returns an empty chunk (the rollout ends) once every task of the composition is done.
    """

    def __init__(self, runner: PolicyRunner, oracle, tasks: list[str], seed: int = 0) -> None:
        """``oracle``: anything with ``skill(history, task) -> z``, such as a ``SkillOracle``."""
        self.runner, self.oracle, self.tasks = runner, oracle, list(tasks)
        self.done: set[str] = set()
        self.generator = torch.Generator().manual_seed(seed)

    def current_task(self, obs: np.ndarray) -> str | None:
        return advance(self.done, self.tasks, obs)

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
