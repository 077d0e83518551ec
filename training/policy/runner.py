"""Running a trained policy: inference, one prompt session (one chunk per call) at a time.

``PolicyRunner.load(run)`` takes the latest checkpoint's EMA weights. A ``PromptSession``
holds one prompt's snapshot (evenly spaced frames, deterministic) and the observation
history, and answers each ``step(observation)`` with the next ``action_horizon`` actions.
``PolicyRunner.rollout`` hands a session to ``env_runner.rollout``, the loop that drives
the simulated kitchen.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from training.policy.config import PolicyConfig
from training.policy.data import snapshot_indices
from training.policy.env_runner import RolloutResult, rollout
from training.policy.model import PromptPolicy
from training.runs import checkpoint_paths, latest_checkpoint, read_checkpoint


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

    def rollout(self, prompt: np.ndarray, seed: int = 0, **options: Any) -> RolloutResult:
        """Run the policy in the kitchen from the standard start (seeded noise).

        ``options`` are ``env_runner.rollout``'s: ``max_steps``, ``render_size``,
        ``on_chunk``, ``camera``, ``render_every``.
        """
        return rollout(self.new_session(prompt, seed).step, self.cfg.obs_horizon, seed, **options)
