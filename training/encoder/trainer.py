"""Training loop: checkpoints with their config, metrics.jsonl, loss-curve PNG, resume.

Run directory layout::

    RUN/config.json                 the EncoderConfig (``EncoderConfig.load`` reads it)
    RUN/run.json                    the data dir, demonstrator and starting weights (training.runs)
    RUN/checkpoints/step_000250.pt  model, optimiser, RNG states, step, elapsed seconds
    RUN/whitening/step_003000.npz   per-embodiment whitening of the last checkpoint (``whiten``)
    RUN/metrics.jsonl               one JSON line per logged step
    RUN/losses.png                  the loss curves
    RUN/alignment.jsonl, .png       alignment diagnostics every ``probe_every`` steps (probe.py)

Each step draws ``batch_episodes`` sequences (half robot, half demonstrator play): with
``sampling="spread"`` (the ``small`` and reference choice) ``frames_per_episode`` sorted random
frames over each whole video and their ``+slide`` partners, with ``"windows"``
``frames_per_episode + slide`` consecutive frames; makes two augmented views, embeds every
anchor frame (with its ``+slide`` partner) and minimises

    L = w_swav SwAV(z1, z2) + w_tcn (TCN(s1) + TCN(s2)) / 2 + w_task Task(paired snippets)

with SwAV's balanced assignment solved per embodiment (``swav_balance``) and the
time-contrastive term on the prototype scores ``s = z C^T`` (``tcn_space``), as the
reference implementation does both.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from training.encoder.augment import augment_uint8
from training.encoder.config import EncoderConfig
from training.encoder.data import (
    TrainingData,
    load_training_data,
    sample_sequences,
    sample_snippets,
    sample_spread,
)
from training.encoder.losses import (
    adversary_scale,
    cross_embodiment_nce_loss,
    cross_embodiment_ot_loss,
    embodiment_adversary_loss,
    reverse_gradient,
    swav_loss,
    task_alignment_loss,
    time_contrastive_loss,
)
from training.encoder.model import Encoder
from training.encoder.plots import plot_alignment
from training.encoder.probe import ALIGNMENT, ALIGNMENT_PLOT, AlignmentProbe
from training.encoder.queue import EmbeddingQueues
from training.runs import (
    METRICS,
    RunDir,
    latest_checkpoint,
    read_checkpoint,
    read_metrics,
    resolve_device,
    seed_everything,
)
from training.train_loop import Schedule, run_steps

LOSS_PLOT = "losses.png"


@dataclass
class StepResult:
    loss: float
    swav: float
    tcn: float
    task: float
    adversary: float = 0.0  # the critic's cross-entropy (ln 2 = it cannot tell the bodies apart)
    cross: float = 0.0  # the cross-embodiment term (``cross_loss``; mean over the two views)


class EncoderTrainer:
    """One run: model, optimiser and the sampling RNGs, steppable for tests."""

    def __init__(self, cfg: EncoderConfig, data: TrainingData, device: str | torch.device = "cpu") -> None:
        self.cfg = cfg
        self.data = data
        self.device = torch.device(device)
        seed_everything(cfg.seed, cfg.threads)
        # Built on the CPU and moved, so a device changes the arithmetic but not the initial
        # weights; every random draw stays on the CPU generators below for the same reason.
        self.model = Encoder(cfg).to(self.device)
        self.optim = torch.optim.AdamW(self.model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.rng = np.random.default_rng(cfg.seed)
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.step = 0
        self.elapsed = 0.0
        self.queues = EmbeddingQueues(cfg.queue_size)

    # -- state ---------------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        return {
            "step": self.step,
            "elapsed": self.elapsed,
            "config": self.cfg.to_dict(),
            "model": self.model.state_dict(),
            "optim": self.optim.state_dict(),
            "rng": self.rng.bit_generator.state,
            "gen": self.gen.get_state(),
        }

    def load_state(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.optim.load_state_dict(state["optim"])
        self.rng.bit_generator.state = state["rng"]
        self.gen.set_state(state["gen"])
        self.step = int(state["step"])
        self.elapsed = float(state.get("elapsed", 0.0))

    # -- one step ------------------------------------------------------------------------
    def losses(self) -> tuple[torch.Tensor, StepResult]:
        cfg = self.cfg
        n_robot = max(1, cfg.batch_episodes // 2)
        n_demo = max(1, cfg.batch_episodes - n_robot)
        frames = cfg.frames_per_episode
        if cfg.sampling == "spread":
            parts = [
                sample_spread(videos, n, frames, cfg.slide, self.rng)
                for videos, n in ((self.data.robot, n_robot), (self.data.demo, n_demo))
            ]
            # Anchors and partners side by side, so one augmentation draw covers a window.
            seqs = torch.cat([torch.cat([a, b], dim=1) for a, b in parts])
        else:
            count = frames + cfg.slide
            seqs = torch.cat(
                [
                    sample_sequences(self.data.robot, n_robot, count, self.rng),
                    sample_sequences(self.data.demo, n_demo, count, self.rng),
                ]
            )
        x = seqs.to(self.device)  # uint8 [b, L, H, W, 3] crosses to the device: 4x fewer bytes
        if cfg.sampling == "spread" and cfg.augment_per == "window":
            # Each (anchor, partner) window its own draw, as the reference augments every window.
            b = x.shape[0]
            pairs = torch.stack([x[:, :frames], x[:, frames:]], dim=2).flatten(0, 1)  # [b F, 2, ...]

            def per_window() -> torch.Tensor:
                out = augment_uint8(pairs, cfg, self.gen)
                out = out.view(b, frames, 2, *out.shape[-3:])
                return torch.cat([out[:, :, 0], out[:, :, 1]], dim=1)

            views = torch.cat([per_window() for _ in range(2)])
        else:
            views = torch.cat([augment_uint8(x, cfg, self.gen) for _ in range(2)])
        # One CNN pass over both views.
        who = self.embodiments([n_robot, n_demo] * 2, views.shape[1])
        if cfg.sampling == "spread":
            b = views.shape[0]
            feats = self.model.frame_features(views.flatten(0, 1), who).view(b, 2 * frames, -1)
            z = self.model.from_features(feats[:, :frames].flatten(0, 1), feats[:, frames:].flatten(0, 1))
            z = z.view(b, frames, -1)
        else:
            z = self.model.embed_sequence(views, who)[:, :frames]
        z1, z2 = z.chunk(2)  # [B, L, D] each: the robot sequences first, then the demonstrator's
        # One balanced assignment per embodiment (robot rows first), or one over the batch.
        groups = [slice(0, n_robot * frames), slice(n_robot * frames, (n_robot + n_demo) * frames)]
        if cfg.swav_balance != "embodiment":
            groups = [slice(0, (n_robot + n_demo) * frames)]
        flat1, flat2 = z1.flatten(0, 1), z2.flatten(0, 1)
        queues = self.queues.read(len(groups)) if self.step >= cfg.queue_start else None
        swav = swav_loss(
            flat1,
            flat2,
            self.model.prototypes,
            cfg.swav_temperature,
            cfg.swav_epsilon,
            cfg.swav_iters,
            groups if cfg.swav_balance == "embodiment" else None,
            queues,
        )
        self.queues.push([torch.cat([flat1[g], flat2[g]]).detach() for g in groups])
        if cfg.tcn_space == "scores":
            protos = F.normalize(self.model.prototypes, dim=1)
            t1, t2 = z1 @ protos.t(), z2 @ protos.t()
        else:
            t1, t2 = z1, z2
        tcn_args = (cfg.tcn_pos_window, cfg.tcn_neg_window, cfg.tcn_negatives, cfg.tcn_temperature, self.gen)
        tcn = 0.5 * (time_contrastive_loss(t1, *tcn_args) + time_contrastive_loss(t2, *tcn_args))
        total = cfg.swav_weight * swav + cfg.tcn_weight * tcn
        task = torch.zeros(())
        if cfg.task_weight > 0 and self.data.paired is not None:
            task = self.task_loss()
            total = total + cfg.task_weight * task
        adversary = torch.zeros(())
        if cfg.adversary_weight > 0:
            z_all = torch.cat([flat1, flat2])
            is_demo = torch.zeros(len(flat1), dtype=torch.bool, device=self.device)
            is_demo[n_robot * frames :] = True  # robot rows first, as in the SwAV groups
            scale = adversary_scale(self.step, cfg.adversary_warmup)
            logits = self.model.critic(reverse_gradient(z_all, scale)).squeeze(-1)
            adversary = embodiment_adversary_loss(logits, torch.cat([is_demo, is_demo]))
            total = total + cfg.adversary_weight * adversary
        cross = torch.zeros(())
        ramp = self.cross_scale()
        if ramp > 0:
            robot_rows, demo_rows = slice(0, n_robot * frames), slice(n_robot * frames, None)
            if cfg.cross_loss == "nce":
                terms = [
                    cross_embodiment_nce_loss(
                        v[robot_rows], v[demo_rows], frames, cfg.cross_temperature, cfg.cross_reg
                    )
                    for v in (flat1, flat2)
                ]
            else:
                terms = [
                    cross_embodiment_ot_loss(v[robot_rows], v[demo_rows], cfg.cross_reg)
                    for v in (flat1, flat2)
                ]
            cross = 0.5 * (terms[0] + terms[1])
            total = total + ramp * cfg.cross_weight * cross
        values = (total, swav, tcn, task, adversary, cross)
        return total, StepResult(*(float(v.detach()) for v in values))

    def embodiments(self, counts: list[int], frames: int) -> torch.Tensor | None:
        """The embodiment of every image of sequences that alternate robot / demonstrator blocks of
        ``counts`` sequences, ``frames`` images each (``embodiment_norm``; None when it is off)."""
        if not self.cfg.embodiment_norm:
            return None
        blocks = [torch.full((n * frames,), k % 2, dtype=torch.long) for k, n in enumerate(counts)]
        return torch.cat(blocks).to(self.device)

    def cross_scale(self) -> float:
        """The cross-embodiment term's share of ``cross_weight`` at this step (0 before ``cross_start``)."""
        cfg = self.cfg
        if cfg.cross_weight <= 0 or self.step < cfg.cross_start:
            return 0.0
        return min(1.0, (self.step - cfg.cross_start + 1) / max(1, cfg.cross_ramp))

    def task_loss(self) -> torch.Tensor:
        cfg = self.cfg
        rf, rl, df, dl = sample_snippets(
            self.data.paired, cfg.task_pairs, cfg.task_frames, cfg.slide, self.rng
        )
        p, f = rf.shape[:2]
        imgs = torch.cat([rf, rl, df, dl]).to(self.device)  # [4 p, f, H, W, 3]
        x = augment_uint8(imgs, cfg, self.gen).flatten(0, 1)
        feats = self.model.frame_features(x, self.embodiments([2 * p, 2 * p], f)).view(4, p * f, -1)
        robot = self.model.from_features(feats[0], feats[1]).view(p, f, -1)
        demo = self.model.from_features(feats[2], feats[3]).view(p, f, -1)
        return task_alignment_loss(robot, demo, cfg.task_temperature, cfg.task_ot_reg, cfg.task_ot_iters)

    def learning_rate(self) -> float:
        """The rate of the coming step (``lr_schedule``; a function of the step, so resuming needs no state)."""
        cfg = self.cfg
        if cfg.lr_schedule == "constant":
            return cfg.lr
        progress = min(1.0, self.step / max(1, cfg.steps))
        return cfg.lr * (0.01 + 0.99 * 0.5 * (1.0 + math.cos(math.pi * progress)))

    def train_step(self) -> StepResult:
        self.model.train()
        start = time.perf_counter()
        for group in self.optim.param_groups:
            group["lr"] = self.learning_rate()
        total, result = self.losses()
        self.optim.zero_grad(set_to_none=True)
        total.backward()
        self.optim.step()
        self.model.normalise_prototypes()
        self.step += 1
        self.elapsed += time.perf_counter() - start
        return result


def train(
    cfg: EncoderConfig,
    data_dir: str | Path,
    demonstrator: str,
    out: str | Path,
    progress: bool = True,
    data: TrainingData | None = None,
    probe: AlignmentProbe | None = None,
    init: str | Path | None = None,
    device: str = "auto",
) -> Path:
    """Train (or resume) an encoder run in ``out``; returns the last checkpoint's path.

    ``data`` / ``probe`` replace what would be read from ``data_dir`` (tests); without a
    probe and with ``data`` given, no alignment diagnostics are logged. ``init`` (an encoder
    run or checkpoint of the same architecture) gives a new run its starting weights, for
    fine-tuning; the optimiser and the step count start afresh. ``device`` (``resolve_device``:
    ``auto`` takes CUDA where there is one) runs the model and augmentation there; checkpoints
    are the same either way and resume on any device.

    A run directory that already holds checkpoints is resumed from its latest one with its
    saved config; only ``steps`` and ``max_minutes`` are taken from ``cfg`` (to extend a run).
    ``cfg.members > 1`` trains an ensemble (``ensemble.train_ensemble``).
    """
    from training.encoder.plots import plot_losses

    run = RunDir(out)
    if cfg.members > 1 or run.config_dict().get("members", 1) > 1:
        from training.encoder.ensemble import train_ensemble

        return train_ensemble(cfg, data_dir, demonstrator, out, progress, device, data, init, train_one=train)
    state = run.resume_state()
    if state is not None:
        saved = EncoderConfig.from_dict(state["config"])
        cfg = saved.replace(steps=cfg.steps, max_minutes=cfg.max_minutes)
    meta = run.meta()
    if meta.get("view_of"):  # its checkpoints are the base run's (training.encoder.views)
        raise ValueError(f"{run.path} is a view of the encoder run {meta['view_of']}: train that run instead")
    if meta.get("demonstrator") not in (None, demonstrator):
        raise ValueError(
            f"{run.path} was trained for demonstrator {meta['demonstrator']!r}, not {demonstrator!r}"
        )
    start = None
    if state is None and init is not None:
        start = Path(init) if Path(init).is_file() else latest_checkpoint(init)
        if start is None:
            raise FileNotFoundError(f"{init}: no encoder checkpoint to start from")
    elif state is not None:
        start = meta.get("init")
    run.write(
        cfg, {"data": str(data_dir), "demonstrator": demonstrator, "init": str(start) if start else None}
    )
    from_dataset = data is None
    if data is None:
        data = load_training_data(
            data_dir, demonstrator, cfg.task_weight > 0, cfg.paired_share, resize=cfg.resize
        )
    trainer = EncoderTrainer(cfg, data, resolve_device(device))
    if state is not None:
        trainer.load_state(state)
    elif start is not None:
        weights = read_checkpoint(start)["model"]
        try:
            trainer.model.load_state_dict(weights)
        except RuntimeError as exc:
            raise ValueError(f"{start}: not an encoder of this run's architecture ({exc})") from exc
    run.truncate_logs(trainer.step, METRICS, ALIGNMENT)  # rows past the checkpoint we resume from
    alignment_path = run.path / ALIGNMENT
    if probe is None and from_dataset and cfg.probe_every > 0:
        probe = AlignmentProbe.from_dataset(data_dir, demonstrator)

    def log_alignment() -> None:
        if probe is None:
            return
        row = {"step": trainer.step, **{k: _round(v) for k, v in probe.measure(trainer.model).items()}}
        with alignment_path.open("a") as f:
            f.write(json.dumps(row) + "\n")
        ln_k = math.log(cfg.prototypes)
        plot_alignment(run.metrics(), read_metrics(alignment_path), ln_k, run.path / ALIGNMENT_PLOT)

    def probe_due(step: int) -> None:
        if probe is not None and step % cfg.probe_every == 0:
            log_alignment()

    run_steps(
        run,
        trainer,
        lambda: dataclasses.asdict(trainer.train_step()),
        trainer.state,
        Schedule.of(cfg),
        resumed=state is not None,
        desc=f"encoder {demonstrator}",
        postfix=("loss", "swav", "tcn"),
        progress=progress,
        on_checkpoint=lambda: plot_losses(run.metrics(), run.path / LOSS_PLOT),
        on_step=probe_due,
    )
    if probe is not None and not any(r["step"] == trainer.step for r in read_metrics(alignment_path)):
        log_alignment()
    plot_losses(run.metrics(), run.path / LOSS_PLOT)
    if cfg.whiten and from_dataset:  # the served run must carry its statistics (RUN/whitening/)
        from training.encoder.embed import run_whitening

        run_whitening(run.path, data_dir, ["robot", demonstrator], run.latest(), progress)
    return run.latest()


def _round(value: float | None) -> float | None:
    return None if value is None else round(float(value), 4)
