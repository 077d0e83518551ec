"""Rollouts with the skill given, not read from a prompt: ``rhyme policy report``'s trials.

A ``SkillTrial`` runs one checkpoint from one seeded start with ``true_skill.SkillOracle``
giving the skill (the robot's own embedding of the task it is on, from reference robot
videos) in place of the skill alignment transformer's prediction, so its success measures
the controller alone. References come either from one held-out robot video
(``demonstration``: four-task trials) or from the training episodes that start with the
trial's task (single-task trials). Trials run in worker processes that build each oracle
once; every trial is seeded, so results do not depend on the number of workers.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import torch

from rhyme_data.dataset import KitchenDataset
from training.encoder.embed import load_embeddings
from training.evaluation.metrics import task_imprecision, task_recall
from training.policy.data import episode_skill_targets, skill_rule
from training.policy.env_runner import rollout
from training.policy.runner import Execution, PolicyRunner


def expert_steps(task: str, seed: int) -> int:
    """Control steps the scripted expert takes to complete ``task`` alone from ``seed``'s start."""
    from sim.expert import run_expert

    episode, _ = run_expert([task], seed)
    segment = episode.segments[0]
    if not segment.success:
        raise RuntimeError(f"the scripted expert does not complete {task!r} from seed {seed}")
    return int(segment.end)


@dataclass(frozen=True)
class SkillTrial:
    checkpoint: str
    tasks: tuple[str, ...]
    seed: int
    max_steps: int
    execution: Execution = Execution()
    # The robot video whose own skills the oracle gives (an eval/robot episode path); "" for
    # the training robot episodes that start with ``tasks[0]`` (single-task trials).
    demonstration: str = ""


_WORKER: dict = {}  # per process: where the references are, their oracles, the runner in use


def demonstration_references(
    data_dir: str | Path, encoder_run: str | Path, demonstration: str, rule: tuple[int, bool]
) -> list:
    """``[(states, skills, segments)]`` of one held-out robot video (``eval/robot/...``).

    ``skills`` are the policy's skill targets (``rule``: ``skill_rule``), the
    segments where each task is the current one by the success test."""
    from training.evaluation.true_skill import progress_segments

    emb = load_embeddings(encoder_run, data_dir, "eval", "robot")
    ep = next(
        (e for e in KitchenDataset(data_dir).episodes("eval", "robot") if e.path == demonstration), None
    )
    if ep is None:
        raise ValueError(f"{data_dir} has no robot eval episode {demonstration!r}")
    states = ep["states"]
    return [
        (states, episode_skill_targets(emb[ep.path], ep.segments, *rule), progress_segments(states, ep.tasks))
    ]


def training_references(data_dir: str | Path, encoder_run: str | Path, rule: tuple[int, bool]) -> list:
    """``[(tasks, (states, skills, segments))]`` of every robot training episode (same form)."""
    from training.evaluation.true_skill import progress_segments

    emb = load_embeddings(encoder_run, data_dir, "robot")
    out = []
    for ep in KitchenDataset(data_dir).episodes("robot"):
        states = ep["states"]
        skills = episode_skill_targets(emb[ep.path], ep.segments, *rule)
        reference = (states, skills, progress_segments(states, ep.tasks))
        out.append((tuple(ep.tasks), reference))
    return out


def first_task_references(training: list, task: str) -> list:
    """Of ``training_references``, the episodes that start with ``task``, up to its completion.

    A dataset with no such episode falls back to every robot frame where ``task`` is current."""
    first, anywhere = [], []
    for tasks, (states, skills, segments) in training:
        if tasks[:1] == (task,) and segments[:1] and segments[0][0] == task:
            first.append((states, skills, segments[:1]))
        anywhere.append((states, skills, [seg for seg in segments if seg[0] == task]))
    return first or anywhere


def _init_worker(data_dir: str, encoder_run: str) -> None:
    torch.set_num_threads(1)
    _WORKER["references"] = (data_dir, encoder_run)


def _oracle(job: SkillTrial, rule: tuple[int, bool]):
    """The skill oracle of a trial (built once per demonstration and skill rule)."""
    from training.evaluation.true_skill import SkillOracle

    key = ("oracle", job.demonstration or job.tasks[0], rule)
    if key not in _WORKER:
        data_dir, encoder_run = _WORKER["references"]
        if job.demonstration:
            refs = demonstration_references(data_dir, encoder_run, job.demonstration, rule)
        else:  # the training episodes' references are shared by every task's oracle
            training_key = ("training", rule)
            if training_key not in _WORKER:
                _WORKER[training_key] = training_references(data_dir, encoder_run, rule)
            refs = first_task_references(_WORKER[training_key], job.tasks[0])
        _WORKER[key] = SkillOracle.from_references(refs)
    return _WORKER[key]


def run_skill_trial(job: SkillTrial) -> dict:
    from training.evaluation.true_skill import TrueSkillController

    if _WORKER.get("path") != job.checkpoint:
        _WORKER["runner"] = PolicyRunner.load(
            Path(job.checkpoint).parent.parent, job.checkpoint, execution=job.execution
        )
        _WORKER["path"] = job.checkpoint
    runner = _WORKER["runner"]
    oracle = _oracle(job, skill_rule(runner.cfg))
    controller = TrueSkillController(runner, oracle, list(job.tasks), seed=job.seed)
    result = rollout(controller, runner.cfg.obs_horizon, job.seed, job.max_steps)
    return {
        "checkpoint_step": runner.step,
        "prompted": list(job.tasks),
        "completed": result.completed_tasks,
        "attempted": result.attempted_tasks,
        "recall": task_recall(job.tasks, result.completed_tasks),
        "imprecision": task_imprecision(job.tasks, result.attempted_tasks),
        "steps": result.steps,
        "seed": job.seed,
    }


def run_skill_trials(
    jobs: list[SkillTrial],
    data_dir: str | Path,
    encoder_run: str | Path,
    workers: int,
    desc: str,
    progress: bool,
) -> list[dict]:
    from tqdm.auto import tqdm

    init = (str(data_dir), str(encoder_run))
    bar = tqdm(total=len(jobs), desc=desc, disable=not progress)
    out: list[dict] = []
    if workers <= 1:
        _init_worker(*init)
        for job in jobs:
            out.append(run_skill_trial(job))
            bar.update()
    else:
        with ProcessPoolExecutor(
            workers, get_context("spawn"), initializer=_init_worker, initargs=init
        ) as pool:
            for trial in pool.map(run_skill_trial, jobs):
                out.append(trial)
                bar.update()
    bar.close()
    return out
