"""``rhyme eval``: prompt a policy with every eval video of a demonstrator and roll it out.

Trials = eval prompts x the run's last ``checkpoints`` checkpoints (the paper: 20 x 5 =
100). Each prompt video is embedded by the encoder (cached under the encoder run); the
rollout starts from the standard start with seed ``base_seed + prompt index``, so every
checkpoint meets the same starts. The first ``videos`` trials are saved as MP4 (overview
camera, 128 px) for watching. With ``workers > 1`` trials run in that many processes (one
torch thread each); a trial's result does not depend on where it ran (the policy's noise
is seeded by the trial's seed).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from sim.dataset import KitchenDataset
from training.encoder.embed import load_embeddings
from training.evaluation.metrics import diagnostics, summarise, task_imprecision, task_recall
from training.policy.runner import DEFAULT_MAX_STEPS, Execution, PolicyRunner

BASE_SEED = 50_000


def evaluate_policy(
    policy_run: str | Path,
    encoder_run: str | Path,
    data_dir: str | Path,
    demonstrator: str,
    checkpoints: int = 5,
    max_steps: int = DEFAULT_MAX_STEPS,
    max_prompts: int | None = None,
    videos: int = 0,
    video_dir: str | Path | None = None,
    progress: bool = True,
    workers: int = 1,
    execution: Execution | None = None,
) -> dict:
    """``{"task_recall", "task_imprecision", "trials", "demonstrator", "checkpoints", "per_trial"}``."""
    from tqdm.auto import tqdm

    ds = KitchenDataset(data_dir)
    eval_demos = ds.card.get("eval_demonstrators", ds.demonstrators)
    if demonstrator not in eval_demos:
        raise ValueError(f"{data_dir} has no eval prompts of {demonstrator!r}; it has {eval_demos}")
    prompts = list(ds.episodes("eval", demonstrator))[:max_prompts]
    if not prompts:
        raise ValueError(f"{data_dir}: no eval prompts for {demonstrator!r}")
    embeddings = load_embeddings(encoder_run, data_dir, "eval", demonstrator)
    paths = PolicyRunner.checkpoints(policy_run, checkpoints)
    if not paths:
        raise FileNotFoundError(f"{policy_run}: no policy checkpoints")
    execution = execution or Execution()
    # A bad override fails here, not in a worker.
    PolicyRunner.load(policy_run, paths[-1], execution=execution)
    jobs = [
        TrialJob(
            str(path),
            i,
            ep.path,
            ep.tasks,
            embeddings[ep.path],
            max_steps,
            demonstrator,
            str(video_dir or ""),
            execution,
        )
        for path in paths
        for i, ep in enumerate(prompts)
    ]
    for job in jobs[: videos if video_dir is not None else 0]:
        job.record = True
    trials: list[dict] = []
    bar = tqdm(total=len(jobs), desc=f"eval {demonstrator}", disable=not progress)
    if workers <= 1:
        _init_worker()  # one torch thread here too: two spin against the physics on 2 cores
        results = map(run_trial, jobs)
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(workers, mp.get_context("spawn"), initializer=_init_worker)
        results = pool.map(run_trial, jobs)
    try:
        for trial in results:
            trials.append(trial)
            bar.update(1)
            bar.set_postfix(recall=f"{summarise(trials)['task_recall']:.2f}")
    finally:
        if workers > 1:
            pool.shutdown(cancel_futures=True)
    bar.close()
    return {
        **summarise(trials),
        "diagnostics": diagnostics(trials),
        "demonstrator": demonstrator,
        "checkpoints": [p.name for p in paths],
        "max_steps": max_steps,
        **asdict(execution),  # inference_steps, sampler, action_horizon: None = the policy's own
        "per_trial": trials,
    }


@dataclass
class TrialJob:
    checkpoint: str
    index: int  # prompt index: the rollout's seed is BASE_SEED + index
    prompt_path: str
    tasks: list[str]
    prompt: np.ndarray  # [T, D] embeddings of the prompt video
    max_steps: int
    demonstrator: str
    video_dir: str
    execution: Execution = Execution()
    record: bool = False


_RUNNERS: dict[str, PolicyRunner] = {}  # per process: the checkpoint being evaluated


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)


def run_trial(job: TrialJob) -> dict:
    """One rollout of one checkpoint with one prompt (runs in the caller or a worker process)."""
    from sim.video import write_video

    runner = _RUNNERS.get(job.checkpoint)
    if runner is None:
        _RUNNERS.clear()  # one checkpoint at a time: jobs come grouped by checkpoint
        runner = _RUNNERS[job.checkpoint] = PolicyRunner.load(
            Path(job.checkpoint).parent.parent,
            job.checkpoint,
            execution=job.execution,
        )
    result = runner.rollout(
        job.prompt,
        seed=BASE_SEED + job.index,
        max_steps=job.max_steps,
        render_size=128 if job.record else None,
    )
    trial = {
        "prompt": job.prompt_path,
        "checkpoint_step": runner.step,
        "prompted": job.tasks,
        "completed": result.completed_tasks,
        "attempted": result.attempted_tasks,
        "recall": task_recall(job.tasks, result.completed_tasks),
        "imprecision": task_imprecision(job.tasks, result.attempted_tasks),
        "steps": result.steps,
    }
    if job.record and result.frames is not None:
        name = f"{job.demonstrator}-{job.prompt_path.rsplit('/', 1)[-1]}-step{runner.step}"
        trial["video"] = str(write_video(Path(job.video_dir) / f"{name}.mp4", result.frames))
    return trial


def write_result(result: dict, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2) + "\n")
    return path
