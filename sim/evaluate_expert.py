"""Measure the scripted expert: per-task and whole-sequence success over seeds."""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from tqdm import tqdm

from sim.tasks import parse_tasks


def _one(args: tuple[list[str], int]) -> dict:
    from sim.expert import run_expert

    tasks, seed = args
    ep, final = run_expert(tasks, seed)
    return {
        "seed": seed,
        "per_task": {s.task: bool(s.success and s.task in final) for s in ep.segments},
        "steps": len(ep.actions),
        "lengths": {s.task: s.end - s.start for s in ep.segments},
    }


def evaluate_expert(
    tasks: Sequence[str] | str, seeds: Sequence[int], workers: int = 1, progress: bool = True
) -> dict:
    """Success of each task (complete at the end of its segment *and* of the episode),
    and of the whole sequence, over ``seeds``."""
    tasks = parse_tasks(tasks)
    jobs = [(tasks, int(s)) for s in seeds]
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            rows = list(tqdm(pool.map(_one, jobs), total=len(jobs), disable=not progress, desc="expert"))
    else:
        rows = [_one(j) for j in tqdm(jobs, disable=not progress, desc="expert")]
    per_task = {t: float(np.mean([r["per_task"].get(t, False) for r in rows])) for t in tasks}
    sequence = float(np.mean([all(r["per_task"].get(t, False) for t in tasks) for r in rows]))
    return {
        "per_task": per_task,
        "sequence_success": sequence,
        "episodes": len(rows),
        "mean_steps": float(np.mean([r["steps"] for r in rows])),
        "max_steps": int(max(r["steps"] for r in rows)),
        "failed_seeds": [r["seed"] for r in rows if not all(r["per_task"].get(t, False) for t in tasks)],
    }
