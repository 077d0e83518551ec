"""The env loop: a chunked controller drives the simulated kitchen, and what it did is recorded.

``rollout(next_chunk, ...)`` runs any controller that maps the last observations to a chunk
of actions (a policy's ``PromptSession.step``, a scripted one in tests) from the standard
start, and returns the executed actions, the tasks completed (in order) and attempted
(moved), for Task Recall / Imprecision, the rendered frames when asked, and its own
timings. Training, evaluation and ``POST /act`` all roll out through it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sim.constants import EVAL_STEPS

# Evaluation horizon: the scripted expert needs 250-400 steps for 4 tasks (servos are
# force-limited), so the paper's 280 would cut off demonstrations the data itself holds.
DEFAULT_MAX_STEPS = EVAL_STEPS


@dataclass
class RolloutResult:
    actions: np.ndarray  # [N, 9] float32, every executed action
    completed_tasks: list[str]  # in order of completion (tasks already done at the start excluded)
    attempted_tasks: list[str]  # objects moved beyond ATTEMPT_EPS at any time (includes completed)
    steps: int
    frames: np.ndarray | None = None  # [N + 1, H, W, 3] uint8 when rendered
    timings_ms: dict[str, float] = field(default_factory=dict)


def rollout(
    next_chunk: Callable[[np.ndarray], np.ndarray],
    obs_horizon: int = 2,
    seed: int = 0,
    max_steps: int = DEFAULT_MAX_STEPS,
    render_size: int | None = None,
    on_chunk: Callable[[int, np.ndarray], None] | None = None,
    camera: str | None = None,
    render_every: int = 1,
) -> RolloutResult:
    """Drive the kitchen with any chunked controller: ``next_chunk(obs_history [k, 30]) -> [n, 9]``.

    With ``render_size`` the start and every ``render_every``-th step are rendered (rendering
    costs ~8x the physics of a step, so long rollouts keep their video affordable).

    Starts from the standard start with ``seed``'s noise; every action of a chunk is
    executed (up to ``max_steps``) before the next chunk is asked for. Tasks complete at
    the start are not counted as completed.
    """
    from sim.env import FrankaKitchenEnv
    from sim.tasks import TASK_NAMES, completed_tasks, moved_tasks

    started = time.perf_counter()
    kwargs: dict = {"width": render_size, "height": render_size} if render_size else {}
    if camera:
        kwargs["camera"] = camera
    env = FrankaKitchenEnv(**kwargs)
    timings = {"policy": 0.0, "physics": 0.0, "render": 0.0}
    try:
        obs, _ = env.reset(seed=seed)
        start_q = obs.copy()
        done_at_start = set(completed_tasks(start_q, TASK_NAMES))
        history = [obs]
        frames = [env.render()] if render_size else None
        actions: list[np.ndarray] = []
        completed: list[str] = []
        attempted: set[str] = set()
        chunk_index = 0
        first_chunk_ms = None
        while len(actions) < max_steps:
            t0 = time.perf_counter()
            chunk = np.asarray(next_chunk(np.stack(history[-obs_horizon:])), dtype=np.float32)
            timings["policy"] += time.perf_counter() - t0
            if first_chunk_ms is None:
                first_chunk_ms = 1e3 * (time.perf_counter() - started)
            if len(chunk) == 0:
                break  # the controller has nothing more to do
            if on_chunk is not None:
                on_chunk(chunk_index, chunk)
            chunk_index += 1
            for action in chunk[: max_steps - len(actions)]:
                t0 = time.perf_counter()
                obs, _, _, _, info = env.step(action.astype(np.float64))
                timings["physics"] += time.perf_counter() - t0
                actions.append(action)
                history = history[-obs_horizon:] + [obs]
                completed += [
                    t for t in info["completed_tasks"] if t not in done_at_start and t not in completed
                ]
                attempted |= set(moved_tasks(obs, start_q))
                if frames is not None and len(actions) % render_every == 0:
                    t0 = time.perf_counter()
                    frames.append(env.render())
                    timings["render"] += time.perf_counter() - t0
    finally:
        env.close()
    ms = {k: 1e3 * v for k, v in timings.items()}
    ms["first_chunk"] = first_chunk_ms or 0.0
    ms["total"] = 1e3 * (time.perf_counter() - started)
    return RolloutResult(
        actions=np.asarray(actions, dtype=np.float32).reshape(-1, 9),
        completed_tasks=completed,
        attempted_tasks=sorted(attempted | set(completed)),
        steps=len(actions),
        frames=np.stack(frames) if frames is not None else None,
        timings_ms=ms,
    )
