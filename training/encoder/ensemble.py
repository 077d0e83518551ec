"""phi as an ensemble: K encoders trained apart, one embedding.

Unpaired training aligns the two bodies only up to systematic swaps that differ from seed
to seed (one encoder sends the robot's top burner to the sphere's bottom burner, another
its slide cabinet to the hinge cabinet; docs/BENCHMARKS.md, "Encoder ensembles"). An
ensemble of ``members`` encoders, member ``k`` trained with seed ``seed + k``, embeds a
window as

    z = [z^1, ..., z^K] / sqrt(K)            (unit, since every z^k is)

so that ``cos(z_a, z_b) = (1 / K) sum_k cos(z^k_a, z^k_b)``: the OT cost ``1 - cos`` between two
frames is the mean of the members' costs, and a swap that one member makes is outvoted
where the others do not make it. The rest of the product sees one encoder of
``cfg.output_dim = K * dim`` (whitening, the store, the policies).

Run directory of an ensemble::

    RUN/config.json                  the ensemble's EncoderConfig (``members`` = K)
    RUN/members/m0 .. m{K-1}/        one ordinary encoder run each (trainer.py's layout)
    RUN/checkpoints/step_003000.pt   the members' weights as one ``EncoderEnsemble``

Members train side by side, one process each with ``threads // workers`` threads (two cores:
two members at one thread each take about the wall time of one member at two threads,
docs/BENCHMARKS.md), and resume on their own; the ensemble checkpoint is written once they
have all finished, at the step they share.
"""

from __future__ import annotations

import multiprocessing
import shutil
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import torch

from training.encoder.config import EncoderConfig
from training.encoder.embed import checkpoint_step, run_whitening
from training.encoder.model import EncoderEnsemble
from training.runs import (
    CHECKPOINTS,
    CONFIG,
    META,
    METRICS,
    RunDir,
    latest_checkpoint,
    read_checkpoint,
    resolve_device,
)

MEMBERS = "members"
# What may differ between the members of one ensemble: how each was run, not what it is.
FREE_FIELDS = frozenset({"seed", "threads", "max_minutes"})


def member_dirs(run: str | Path, members: int) -> list[Path]:
    return [Path(run) / MEMBERS / f"m{k}" for k in range(members)]


def parallel_workers(cfg: EncoderConfig, device: torch.device) -> int:
    """Members trained at once: one per thread on the CPU (one at a time on a GPU or with one thread)."""
    if device.type != "cpu" or cfg.threads < 2:
        return 1
    return min(cfg.members, cfg.threads)


def finished(member: Path, steps: int) -> Path | None:
    """A member run's last checkpoint if it has reached ``steps`` (then it needs no process)."""
    last = latest_checkpoint(member)
    return last if last is not None and checkpoint_step(member, last) >= steps else None


def train_ensemble(
    cfg: EncoderConfig,
    data_dir: str | Path,
    demonstrator: str,
    out: str | Path,
    progress: bool = True,
    device: str = "auto",
    data: object = None,
    init: str | Path | None = None,
    *,
    train_one: Callable[..., Path],
) -> Path:
    """Train (or resume) every member of an ensemble run in ``out``; returns its checkpoint.

    A run that already has a config keeps it; only ``steps`` and ``max_minutes`` come from
    ``cfg``, as for one encoder. ``train_one`` is ``trainer.train``, which trains a member
    (passed in, since ``trainer.train`` hands ensembles to this function). Members that stop
    on ``max_minutes`` before ``steps`` leave the ensemble checkpoint at the step all of them
    reached; running again resumes them.
    """
    if data is not None or init is not None:
        raise ValueError("an ensemble (members > 1) trains from a dataset directory, without init weights")
    run = RunDir(out)
    if run.has_config():
        saved = run.config(EncoderConfig)
        cfg = saved.replace(steps=cfg.steps, max_minutes=cfg.max_minutes)
    meta = run.meta()
    if meta.get("view_of"):  # its checkpoints are the base run's (views.py)
        raise ValueError(f"{run.path} is a view of the encoder run {meta['view_of']}: train that run instead")
    if meta.get("demonstrator") not in (None, demonstrator):
        raise ValueError(
            f"{run.path} was trained for demonstrator {meta['demonstrator']!r}, not {demonstrator!r}"
        )
    run.write(cfg, {**meta, "data": str(data_dir), "demonstrator": demonstrator, "init": None})
    dev = resolve_device(device)
    workers = parallel_workers(cfg, dev)
    threads = max(1, cfg.threads // workers) if cfg.threads > 0 else 0
    dirs = member_dirs(run.path, cfg.members)
    checkpoints: list[Path | None] = [finished(d, cfg.steps) for d in dirs]
    jobs = {
        k: (cfg.member(k, threads), str(data_dir), demonstrator, str(d), progress and workers == 1)
        for k, d in enumerate(dirs)
        if checkpoints[k] is None
    }
    if workers == 1 or len(jobs) == 1:
        for k, job in jobs.items():
            checkpoints[k] = Path(train_one(*job, device=device))
    elif jobs:
        # spawn: a forked child would inherit the parent's torch thread pool and locks
        with ProcessPoolExecutor(
            min(workers, len(jobs)), mp_context=multiprocessing.get_context("spawn")
        ) as pool:
            futures = {k: pool.submit(train_one, *job, device=device) for k, job in jobs.items()}
            for k, future in futures.items():
                checkpoints[k] = Path(future.result())
    path = assemble(run.path, cfg, [c for c in checkpoints if c is not None])
    if cfg.whiten:  # the served run carries its statistics (RUN/whitening/), as one encoder does
        run_whitening(run.path, data_dir, ["robot", demonstrator], path, progress)
    return path


def assemble(run: Path, cfg: EncoderConfig, checkpoints: list[Path]) -> Path:
    """Write the ensemble checkpoint from the members' latest ones (once per shared step)."""
    step = min(checkpoint_step(run, c) for c in checkpoints)
    target = RunDir(run).checkpoints / f"step_{step:06d}.pt"
    if target.is_file():
        return target
    states = [read_checkpoint(c) for c in checkpoints]
    model = EncoderEnsemble(cfg)
    for member, state in zip(model.members, states, strict=True):
        member.load_state_dict(state["model"])
    state: dict[str, Any] = {
        "step": step,
        "elapsed": max(float(s.get("elapsed", 0.0)) for s in states),
        "config": cfg.to_dict(),
        "model": model.state_dict(),
        "member_steps": [int(s["step"]) for s in states],
    }
    return RunDir(run).save(state, cfg.keep_checkpoints)


def ensemble_from_runs(runs: list[str | Path], out: str | Path) -> Path:
    """An ensemble run in ``out`` from finished encoder runs of one config (seeds apart).

    Each run's latest checkpoint, config and run.json are copied into ``out/members/mK``, so
    ``out`` stands on its own; returns the ensemble checkpoint. The runs must agree on every
    config field but ``FREE_FIELDS`` and on their demonstrator.
    """
    if len(runs) < 2:
        raise ValueError(f"an ensemble needs at least two encoder runs, got {len(runs)}")
    out = Path(out)
    if RunDir(out).has_config():
        raise ValueError(f"{out} already holds a run: choose a new --out")
    configs, metas, lasts = [], [], []
    for run in runs:
        last = latest_checkpoint(run)
        if last is None:
            raise FileNotFoundError(f"{run}: no encoder checkpoint")
        lasts.append(last)
        configs.append(EncoderConfig.from_dict(read_checkpoint(last)["config"]))
        metas.append(RunDir(run).meta())
    if any(c.members > 1 for c in configs):
        raise ValueError("an ensemble's members must be single encoders, not ensembles")
    base = {k: v for k, v in configs[0].to_dict().items() if k not in FREE_FIELDS}
    for run, c in zip(runs[1:], configs[1:], strict=True):
        other = {k: v for k, v in c.to_dict().items() if k not in FREE_FIELDS}
        differ = sorted(k for k in base if base[k] != other[k])
        if differ:
            raise ValueError(f"{run} differs from {runs[0]} in {', '.join(differ)}: members share one config")
    demonstrators = {m.get("demonstrator") for m in metas}
    if len(demonstrators) != 1:
        raise ValueError(
            f"the runs were trained for different demonstrators: {sorted(map(str, demonstrators))}"
        )
    cfg = configs[0].replace(members=len(runs))
    copies = []
    for run, last, dest in zip(runs, lasts, member_dirs(out, len(runs)), strict=True):
        (dest / CHECKPOINTS).mkdir(parents=True, exist_ok=True)
        for name in (CONFIG, META, METRICS):
            if (Path(run) / name).is_file():
                shutil.copy2(Path(run) / name, dest / name)
        copies.append(Path(shutil.copy2(last, dest / CHECKPOINTS / last.name)))
    meta = {**metas[0], "init": None, "members_from": [str(r) for r in runs]}
    RunDir(out).write(cfg, meta)
    return assemble(out, cfg, copies)
