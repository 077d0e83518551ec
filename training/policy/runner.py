"""Running a trained policy: prompt sessions (one chunk per call) and rollouts in the sim.

``PolicyRunner.load(run)`` takes the latest checkpoint's EMA weights. A ``PromptSession``
holds one prompt's snapshot (evenly spaced frames, deterministic) and the observation
history, and answers each ``step(observation)`` with the next ``action_horizon`` actions.
``rollout`` drives ``FrankaKitchenEnv`` with it from the standard start and records what
was completed and what was attempted (moved), for Task Recall / Imprecision.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from sim.constants import EVAL_STEPS
from training.policy.config import PolicyConfig
from training.policy.data import snapshot_indices
from training.policy.model import PromptPolicy
from training.runs import checkpoint_paths, latest_checkpoint, read_checkpoint

# Evaluation horizon: the scripted expert needs 250-400 steps for 4 tasks (servos are
# force-limited), so the paper's 280 would cut off demonstrations the data itself holds.
DEFAULT_MAX_STEPS = EVAL_STEPS


@dataclass(frozen=True)
class Execution:
    """How to run a trained policy other than as it was configured; none of it touches weights.

    ``None`` keeps the checkpoint's own value. ``action_horizon`` is how many actions of
    each predicted chunk run before the policy is asked again (shorter: more reactive, more
    calls); ``inference_steps`` / ``sampler`` only matter to the diffusion head.
    """

    inference_steps: int | None = None
    sampler: str | None = None
    action_horizon: int | None = None

    def given(self) -> dict[str, int | str]:
        return {k: v for k, v in asdict(self).items() if v is not None}

    def apply(self, cfg: PolicyConfig) -> PolicyConfig:
        return cfg.replace(**self.given())  # validated by PolicyConfig


@dataclass
class RolloutResult:
    actions: np.ndarray  # [N, 9] float32, every executed action
    completed_tasks: list[str]  # in order of completion (tasks already done at the start excluded)
    attempted_tasks: list[str]  # objects moved beyond ATTEMPT_EPS at any time (includes completed)
    steps: int
    frames: np.ndarray | None = None  # [N + 1, H, W, 3] uint8 when rendered
    timings_ms: dict[str, float] = field(default_factory=dict)


def check_prompt(prompt: np.ndarray, emb_dim: int) -> np.ndarray:
    prompt = np.asarray(prompt, dtype=np.float32)
    if prompt.ndim != 2 or prompt.shape[1] != emb_dim:
        raise ValueError(f"prompt embeddings must have shape [T, {emb_dim}], got {list(prompt.shape)}")
    if len(prompt) == 0:
        raise ValueError("prompt embeddings are empty (0 frames)")
    if not np.all(np.isfinite(prompt)):
        raise ValueError("prompt embeddings contain NaN or Inf")
    return prompt


class PromptSession:
    """One prompt, one episode: call ``step`` with the newest observation(s) for the next chunk."""

    def __init__(self, runner: PolicyRunner, prompt: np.ndarray, seed: int | None = None) -> None:
        cfg = runner.cfg
        self.runner = runner
        prompt = check_prompt(prompt, cfg.emb_dim)
        self.snapshot = torch.from_numpy(prompt[snapshot_indices(len(prompt), cfg.snapshot)])[None]
        self.history: list[np.ndarray] = []
        self.generator = torch.Generator().manual_seed(0 if seed is None else seed)
        self.last_skill: np.ndarray | None = None

    def step(self, observation: np.ndarray) -> np.ndarray:
        """Observation ``[30]`` (or the last few ``[k, 30]``, newest last) -> actions ``[action_horizon, 9]``.

        The observation history the policy reads is the last ``obs_horizon`` observations
        received; missing ones (the first call) repeat the oldest, as in training.
        """
        cfg = self.runner.cfg
        obs = np.asarray(observation, dtype=np.float32)
        obs = obs[None] if obs.ndim == 1 else obs
        if obs.ndim != 2 or obs.shape[1] != cfg.obs_dim or len(obs) == 0:
            raise ValueError(
                f"observation must have shape [{cfg.obs_dim}] or [k, {cfg.obs_dim}], got {list(obs.shape)}"
            )
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation contains NaN or Inf")
        self.history = (self.history + list(obs))[-cfg.obs_horizon :]
        hist = [self.history[0]] * (cfg.obs_horizon - len(self.history)) + self.history
        with self.runner.lock:
            actions, z_hat = self.runner.model.act(
                torch.from_numpy(np.stack(hist))[None], self.snapshot, generator=self.generator
            )
        self.last_skill = z_hat[0].numpy()
        return actions[0, : cfg.action_horizon].numpy().astype(np.float32)


class PolicyRunner:
    def __init__(self, model: PromptPolicy, step: int, meta: dict, path: Path) -> None:
        import threading

        self.model = model.eval()
        self.cfg: PolicyConfig = model.cfg
        self.step = step
        self.meta = meta
        self.path = path
        self.lock = threading.Lock()  # torch modules are shared; one forward pass at a time

    @classmethod
    def load(
        cls,
        run: str | Path,
        checkpoint: str | Path | None = None,
        ema: bool = True,
        execution: Execution | None = None,
    ) -> PolicyRunner:
        """The latest (or the named) checkpoint, run as its config says or as ``execution`` overrides."""
        path = Path(checkpoint) if checkpoint else latest_checkpoint(run)
        if path is None:
            raise FileNotFoundError(f"{run}: no policy checkpoints")
        state = read_checkpoint(path)
        cfg = PolicyConfig.from_checkpoint(state["config"], path)
        if execution is not None:
            cfg = execution.apply(cfg)
        model = PromptPolicy(cfg)
        model.load_state_dict(state["ema" if ema else "model"])
        return cls(model, int(state["step"]), state.get("meta", {}), path)

    @staticmethod
    def checkpoints(run: str | Path, last: int) -> list[Path]:
        """The newest ``last`` checkpoints of a run (the evaluation averages over them)."""
        return checkpoint_paths(run)[-last:]

    def new_session(self, prompt: np.ndarray, seed: int | None = None) -> PromptSession:
        return PromptSession(self, prompt, seed)

    def rollout(
        self,
        prompt: np.ndarray,
        seed: int = 0,
        max_steps: int = DEFAULT_MAX_STEPS,
        render_size: int | None = None,
        on_chunk: Callable[[int, np.ndarray], None] | None = None,
        camera: str | None = None,
        render_every: int = 1,
    ) -> RolloutResult:
        """Run the policy in the kitchen from the standard start (seeded noise) for ``max_steps``."""
        session = self.new_session(prompt, seed)
        return rollout(
            session.step, self.cfg.obs_horizon, seed, max_steps, render_size, on_chunk, camera, render_every
        )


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
