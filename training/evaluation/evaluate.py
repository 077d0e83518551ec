"""``rhyme eval``: prompt a policy with every eval video of a demonstrator and roll it out.

Trials = eval prompts x the run's last ``checkpoints`` checkpoints (the paper: 20 x 5 =
100). Each prompt video is embedded by the encoder (cached under the encoder run); the
rollout starts from the standard start with seed ``base_seed + prompt index``, so every
checkpoint meets the same starts. The first ``videos`` trials are saved as MP4 (overview
camera, prompt tasks in the file name's JSON twin) for watching.
"""

from __future__ import annotations

import json
from pathlib import Path

from sim.dataset import KitchenDataset
from training.encoder.embed import load_embeddings
from training.evaluation.metrics import summarise, task_imprecision, task_recall
from training.policy.runner import DEFAULT_MAX_STEPS, PolicyRunner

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
) -> dict:
    """``{"task_recall", "task_imprecision", "trials", "demonstrator", "checkpoints", "per_trial"}``."""
    from tqdm.auto import tqdm

    from sim.video import write_video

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
    trials: list[dict] = []
    bar = tqdm(total=len(paths) * len(prompts), desc=f"eval {demonstrator}", disable=not progress)
    for path in paths:
        runner = PolicyRunner.load(policy_run, path)
        for i, ep in enumerate(prompts):
            record_video = video_dir is not None and len(trials) < videos
            result = runner.rollout(
                embeddings[ep.path],
                seed=BASE_SEED + i,
                max_steps=max_steps,
                render_size=128 if record_video else None,
            )
            trial = {
                "prompt": ep.path,
                "checkpoint_step": runner.step,
                "prompted": ep.tasks,
                "completed": result.completed_tasks,
                "attempted": result.attempted_tasks,
                "recall": task_recall(ep.tasks, result.completed_tasks),
                "imprecision": task_imprecision(ep.tasks, result.attempted_tasks),
                "steps": result.steps,
            }
            if record_video and result.frames is not None:
                name = f"{demonstrator}-{ep.path.rsplit('/', 1)[-1]}-step{runner.step}"
                trial["video"] = str(write_video(Path(video_dir) / f"{name}.mp4", result.frames))
            trials.append(trial)
            bar.update(1)
            bar.set_postfix(recall=f"{summarise(trials)['task_recall']:.2f}")
    bar.close()
    return {
        **summarise(trials),
        "demonstrator": demonstrator,
        "checkpoints": [p.name for p in paths],
        "max_steps": max_steps,
        "per_trial": trials,
    }


def write_result(result: dict, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2) + "\n")
    return path
