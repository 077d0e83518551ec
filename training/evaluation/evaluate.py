"""``rhyme eval``: prompt a policy with every eval video of a demonstrator and roll it out.

Trials = eval prompts x the run's last ``checkpoints`` checkpoints (the paper: 20 x 5 =
100; the ``small`` data: 24 x 5 = 120). Each prompt video is embedded by the encoder (cached
under the encoder run); the rollout starts from the standard start with seed
``BASE_SEED + prompt index``, so every checkpoint meets the same starts.

Beside them runs the **null-prompt control**: each checkpoint prompted with ``null_prompts``
videos that show no task, each a still of eval prompt k's first frame (the start state in
the demonstrator's embodiment) as long as that prompt, rolled out from prompt k's start.
What a policy does then is what it does without reading a prompt.

The result holds the headline figures (``training.evaluation.summary.evaluation_figures``:
task recall / imprecision, prompt-specific recall, exact match, the null prompt, the prompt
set's blind ceiling) and every trial's record, from which each of them recomputes::

    {"prompt_index", "prompt", "prompt_tasks", "checkpoint", "checkpoint_step", "seed",
     "completed_tasks" (in order), "attempted_tasks", "steps", "recall", "imprecision", "exact"}

(null-prompt trials, under ``null_prompt.per_trial``, have ``prompt_tasks`` [] and no
recall of their own). The first ``videos`` trials are saved as MP4 (overview
camera, 128 px) for watching. With ``workers > 1`` trials run in that many processes (one
torch thread each); a trial's result does not depend on where it ran (the policy's noise
is seeded by the trial's seed).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from rhyme_data.dataset import Episode, KitchenDataset
from training.encoder.embed import embodiment_of, load_embeddings
from training.encoder.identity import check_trained_on
from training.evaluation.metrics import exact_match, task_imprecision, task_recall
from training.evaluation.summary import diagnostics, evaluation_figures, summarise
from training.policy.env_runner import DEFAULT_MAX_STEPS
from training.policy.prompts import check_embeddings
from training.policy.runner import Execution, PolicyRunner

BASE_SEED = 50_000
NULL_PROMPTS = 6  # null-prompt rollouts per checkpoint (one per default held-out composition)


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
    null_prompts: int = NULL_PROMPTS,
) -> dict:
    """The evaluation document (module docstring); ``null_prompts`` 0 skips the control."""
    from tqdm.auto import tqdm

    ds = KitchenDataset(data_dir)
    eval_demos = ds.card.get("eval_demonstrators", ds.demonstrators)
    if demonstrator not in eval_demos:
        raise ValueError(f"{data_dir} has no eval prompts of {demonstrator!r}; it has {eval_demos}")
    prompts = list(ds.episodes("eval", demonstrator))[:max_prompts]
    if not prompts:
        raise ValueError(f"{data_dir}: no eval prompts for {demonstrator!r}")
    paths = PolicyRunner.checkpoints(policy_run, checkpoints)
    if not paths:
        raise FileNotFoundError(f"{policy_run}: no policy checkpoints")
    execution = execution or Execution()
    # A bad override fails here, not in a worker.
    runner = PolicyRunner.load(policy_run, paths[-1], execution=execution)
    check_embeddings(runner.cfg.mode, encoder_run)  # the prompts embedded as the policy was trained
    check_trained_on(runner.meta, encoder_run, policy_run)  # ... and by the weights it was trained on
    embeddings = load_embeddings(encoder_run, data_dir, "eval", demonstrator)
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
    if null_prompts > 0:
        stills = null_prompt_embeddings(encoder_run, prompts[:null_prompts], demonstrator)
        jobs += [
            TrialJob(
                str(path),
                i,
                f"null:{ep.path}",
                [],
                still,
                max_steps,
                demonstrator,
                "",
                execution,
            )
            for path in paths
            for i, (ep, still) in enumerate(zip(prompts[:null_prompts], stills, strict=True))
        ]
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
    null_trials: list[dict] = []
    try:
        for trial in results:
            (null_trials if trial["null"] else trials).append(trial)
            bar.update(1)
            if trials:
                bar.set_postfix(recall=f"{summarise(trials)['task_recall']:.2f}")
    finally:
        if workers > 1:
            pool.shutdown(cancel_futures=True)
    bar.close()
    figures = evaluation_figures(trials, null_trials)
    if figures["null_prompt"] is not None:
        figures["null_prompt"]["per_trial"] = null_trials
    return {
        **figures,
        "diagnostics": diagnostics(trials),
        "demonstrator": demonstrator,
        "checkpoints": [p.name for p in paths],
        "max_steps": max_steps,
        **asdict(execution),  # inference_steps, sampler, action_horizon: None = the policy's own
        "per_trial": trials,
    }


def null_prompt_embeddings(
    encoder_run: str | Path, prompts: list[Episode], demonstrator: str
) -> list[np.ndarray]:
    """phi of a still of each prompt's first frame, repeated for the prompt's length: a video
    of the start state, in the prompt's embodiment, that shows no task."""
    from training.encoder.runner import EncoderRunner

    phi = EncoderRunner.load(encoder_run)
    who = embodiment_of("eval", demonstrator)
    out = []
    for ep in prompts:
        first = ep.group["frames"][:1]
        out.append(phi.embed(np.repeat(first, len(ep), axis=0), who))
    return out


@dataclass
class TrialJob:
    checkpoint: str
    index: int  # prompt index: the rollout's seed is BASE_SEED + index
    prompt_path: str  # "null:<path>" for the null-prompt control on that prompt's start
    tasks: list[str]  # [] for a null prompt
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
    from rhyme_data.video import write_video

    runner = _RUNNERS.get(job.checkpoint)
    if runner is None:
        _RUNNERS.clear()  # one checkpoint at a time: jobs come grouped by checkpoint
        runner = _RUNNERS[job.checkpoint] = PolicyRunner.load(
            Path(job.checkpoint).parent.parent,
            job.checkpoint,
            execution=job.execution,
        )
    seed = BASE_SEED + job.index
    result = runner.rollout(
        job.prompt,
        seed=seed,
        max_steps=job.max_steps,
        render_size=128 if job.record else None,
    )
    trial = {
        "prompt_index": job.index,
        "prompt": job.prompt_path,
        "prompt_tasks": list(job.tasks),
        "checkpoint": Path(job.checkpoint).name,
        "checkpoint_step": runner.step,
        "seed": seed,
        "completed_tasks": list(result.completed_tasks),
        "attempted_tasks": list(result.attempted_tasks),
        "steps": result.steps,
        "null": not job.tasks,
    }
    if job.tasks:
        trial["recall"] = task_recall(job.tasks, result.completed_tasks)
        trial["imprecision"] = task_imprecision(job.tasks, result.attempted_tasks)
        trial["exact"] = exact_match(job.tasks, result.completed_tasks)
    if job.record and result.frames is not None:
        name = f"{job.demonstrator}-{job.prompt_path.rsplit('/', 1)[-1]}-step{runner.step}"
        trial["video"] = str(write_video(Path(job.video_dir) / f"{name}.mp4", result.frames))
    return trial


def write_result(result: dict, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2) + "\n")
    return path
