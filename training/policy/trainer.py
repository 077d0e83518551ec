"""Policy training, top to bottom: embeddings -> prompts -> windows -> head + skill loss.

Run directory layout::

    RUN/config.json                 the PolicyConfig (``PolicyConfig.load`` reads it)
    RUN/run.json                    data, encoder, demonstrator, store (training.runs)
    RUN/prompts/imagined-<m>.npz    Imagine-Demo prompts (rhyme modes), with the answers in .json
    RUN/checkpoints/step_NNNNNN.pt  model, EMA model, optimiser, schedule, RNG, step, elapsed
    RUN/metrics.jsonl, RUN/losses.png

A run that holds checkpoints resumes from the latest; only ``steps`` and ``max_minutes``
may change (to extend it).
"""

from __future__ import annotations

import copy
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rhyme_data.dataset import KitchenDataset
from training.encoder.embed import load_embeddings
from training.encoder.plots import plot_losses
from training.modes import metric_of
from training.policy.config import PolicyConfig
from training.policy.data import (
    PolicyData,
    composition_peers,
    episode_skill_targets,
    load_robot_episodes,
    robot_dims,
    sample_batch,
    skill_rule,
    start_weights,
)
from training.policy.model import PromptPolicy
from training.policy.prompts import PROMPTS, check_embeddings, confident_episodes, mode_prompts
from training.runs import RunDir, read_checkpoint, seed_everything
from training.train_loop import Schedule, run_steps

LOSS_PLOT = "losses.png"
LOSS_KEYS = ("loss", "head", "skill")


def warmup_cosine(step: int, warmup: int, total: int) -> float:
    """Learning-rate factor: linear warm-up to 1, then cosine decay to 0 at ``total``."""
    if step < warmup:
        return (step + 1) / warmup
    progress = (step - warmup) / max(1, total - warmup)
    return 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))


class PolicyTrainer:
    def __init__(self, cfg: PolicyConfig, data: PolicyData) -> None:
        seed_everything(cfg.seed, cfg.threads)
        self.cfg = cfg
        self.data = data
        self.model = PromptPolicy(cfg)
        self.model.features.fit(data.states)
        self.model.action_norm.fit(np.concatenate(data.actions))
        self.ema = copy.deepcopy(self.model).requires_grad_(False)
        self.optim = torch.optim.AdamW(self.model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.sched = torch.optim.lr_scheduler.LambdaLR(
            self.optim, lambda s: warmup_cosine(s, cfg.warmup_steps, cfg.steps)
        )
        self.rng = np.random.default_rng(cfg.seed)
        self.step = 0
        self.elapsed = 0.0

    def ema_decay(self) -> float:
        return min(self.cfg.ema_max, 1 - (1 + self.step / 10) ** -self.cfg.ema_power)

    def train_step(self) -> dict[str, float]:
        started = time.perf_counter()
        cfg = self.cfg
        self.model.train()
        batch = sample_batch(
            self.data,
            cfg.batch_size,
            cfg.obs_horizon,
            cfg.pred_horizon,
            cfg.snapshot,
            self.rng,
            cfg.sat_rows,
            cfg.peer_prompt_share,
        )
        losses = self.model.losses(batch["obs"], batch["actions"], batch["skill"], batch["snapshot"])
        self.optim.zero_grad(set_to_none=True)
        losses["loss"].backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), 1.0)
        self.optim.step()
        self.sched.step()
        with torch.no_grad():
            decay = self.ema_decay()
            torch._foreach_lerp_(list(self.ema.parameters()), list(self.model.parameters()), 1 - decay)
            for e, b in zip(self.ema.buffers(), self.model.buffers(), strict=True):
                e.copy_(b)
        self.step += 1
        self.elapsed += time.perf_counter() - started
        return {k: float(v.detach()) for k, v in losses.items()} | {"lr": self.sched.get_last_lr()[0]}

    def state(self, meta: dict[str, Any]) -> dict[str, Any]:
        return {
            "step": self.step,
            "elapsed": self.elapsed,
            "config": self.cfg.to_dict(),
            "meta": meta,
            "model": self.model.state_dict(),
            "ema": self.ema.state_dict(),
            "optim": self.optim.state_dict(),
            "sched": self.sched.state_dict(),
            "rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
        }

    def load_state(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.ema.load_state_dict(state["ema"])
        self.optim.load_state_dict(state["optim"])
        self.sched.load_state_dict(state["sched"])
        self.rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
        self.step = int(state["step"])
        self.elapsed = float(state["elapsed"])


def prepare_data(
    cfg: PolicyConfig,
    run: Path,
    data_dir: str | Path,
    encoder_run: str | Path,
    demonstrator: str,
    store_dir: str | Path | None,
    imagine_url: str | None,
    progress: bool,
) -> PolicyData:
    """Robot windows plus the mode's prompt sources, everything embedded by ``encoder_run``."""
    robot = load_embeddings(encoder_run, data_dir, "robot", progress=progress)
    names, states, actions, skills = load_robot_episodes(data_dir, robot, noisy=cfg.noisy_episodes)
    episodes = {ep.path: ep for ep in KitchenDataset(data_dir).episodes("robot")}
    skills = [
        episode_skill_targets(z, episodes[n].segments, *skill_rule(cfg))
        for n, z in zip(names, skills, strict=True)
    ]
    robot = {n: robot[n] for n in names}
    sources = mode_prompts(
        cfg.mode,
        run,
        encoder_run,
        data_dir,
        demonstrator,
        robot,
        store_dir,
        imagine_url,
        cfg.imagine_segments,
        cfg.imagine_frames,
        progress,
    )
    if cfg.imagine_keep < 1.0 and "imagined" in sources:
        answers = json.loads((run / PROMPTS / f"imagined-{metric_of(cfg.mode)}.json").read_text())
        kept = confident_episodes({n: answers[n] for n in names}, cfg.imagine_keep)
        sources["imagined"] = {n: (z if n in kept else None) for n, z in sources["imagined"].items()}
    peers = composition_peers([tuple(episodes[n].tasks) for n in names])
    weights = None
    if cfg.start_balance > 0:
        firsts = [
            (episodes[n].segments[0][0], episodes[n].segments[0][2]) if episodes[n].segments else None
            for n in names
        ]
        weights = start_weights(firsts, np.array([len(s) for s in states]), cfg.start_balance)
    return PolicyData(
        names,
        states,
        actions,
        skills,
        {k: [v[n] for n in names] for k, v in sources.items()},
        peers,
        weights,
    )


def train(
    cfg: PolicyConfig,
    data_dir: str | Path,
    encoder_run: str | Path,
    demonstrator: str,
    out: str | Path,
    store_dir: str | Path | None = None,
    imagine_url: str | None = None,
    progress: bool = True,
) -> Path:
    """Train (or resume) a policy run in ``out``; returns the last checkpoint's path."""
    from training.encoder.identity import check_trained_on, encoder_digest
    from training.encoder.model import load_encoder

    run = RunDir(out)
    last = run.latest()
    state = read_checkpoint(last) if last else None
    if state is not None:
        saved = PolicyConfig.from_checkpoint(state["config"], last)
        if saved.mode != cfg.mode:
            raise ValueError(f"{run.path} holds a {saved.mode} policy, not {cfg.mode}")
        if saved.head != cfg.head:
            raise ValueError(f"{run.path} holds a policy with a {saved.head} head, not {cfg.head}")
        cfg = saved.replace(steps=cfg.steps, max_minutes=cfg.max_minutes)
    _, enc_cfg, enc_step = load_encoder(encoder_run)
    check_embeddings(cfg.mode, encoder_run)
    if state is not None:  # resumed on other weights, its first steps and its last would disagree
        check_trained_on(state["meta"], encoder_run, run.path)
    cfg = cfg.replace(emb_dim=enc_cfg.output_dim)
    if state is None:  # sizes come from the data: the kitchen's 30 / 9, or an imported robot's own
        obs_dim, action_dim = robot_dims(data_dir)
        cfg = cfg.replace(obs_dim=obs_dim, action_dim=action_dim)
    meta = {
        "data": str(data_dir),
        "encoder": str(encoder_run),
        "encoder_step": enc_step,
        "encoder_digest": encoder_digest(encoder_run),
        "demonstrator": demonstrator,
        "store": str(store_dir) if store_dir else None,
        "imagine_url": imagine_url,
    }
    if state is not None and state["meta"]["demonstrator"] != demonstrator:
        raise ValueError(
            f"{run.path} was trained for {state['meta']['demonstrator']!r}, not {demonstrator!r}"
        )
    run.write(cfg, meta)
    data = prepare_data(cfg, run.path, data_dir, encoder_run, demonstrator, store_dir, imagine_url, progress)
    trainer = PolicyTrainer(cfg, data)
    if state is not None:
        trainer.load_state(state)
    run.truncate_logs(trainer.step)
    run_steps(
        run,
        trainer,
        trainer.train_step,
        lambda: trainer.state(meta),
        Schedule.of(cfg),
        resumed=state is not None,
        desc=f"policy {cfg.mode}",
        postfix=("head", "skill"),
        progress=progress,
    )
    plot_losses(run.metrics(), run.path / LOSS_PLOT, LOSS_KEYS)
    return run.latest()
