"""Run-directory helpers shared by every trainer: seeding, checkpoints, metrics lines.

A run directory holds ``config.json``, ``checkpoints/step_NNNNNN.pt`` (written atomically,
the oldest pruned) and ``metrics.jsonl`` (one JSON object per logged step).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rhyme_common.atomic import atomic_path

CONFIG = "config.json"
METRICS = "metrics.jsonl"
CHECKPOINTS = "checkpoints"


def seed_everything(seed: int, threads: int = 0) -> None:
    """Seed torch and numpy; deterministic kernels where torch has them on this device."""
    torch.manual_seed(seed)
    np.random.seed(seed)
    torch.use_deterministic_algorithms(True, warn_only=True)
    if threads > 0:
        torch.set_num_threads(threads)


def checkpoint_paths(run: str | Path) -> list[Path]:
    folder = Path(run) / CHECKPOINTS
    return sorted(folder.glob("step_*.pt")) if folder.is_dir() else []


def latest_checkpoint(run: str | Path) -> Path | None:
    paths = checkpoint_paths(run)
    return paths[-1] if paths else None


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """A checkpoint's state dict, on the CPU: the one place a run's ``.pt`` file is read.

    Checkpoints hold configs and numpy state beside the tensors, so they are unpickled in full
    (``weights_only=False``): load only runs you trust, as with any pickle.
    """
    return torch.load(path, map_location="cpu", weights_only=False)


def save_checkpoint(run: Path, state: dict[str, Any], keep: int) -> Path:
    """Write ``state`` (which holds ``step``) atomically; keep only the newest ``keep`` (0 = all)."""
    folder = Path(run) / CHECKPOINTS
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"step_{state['step']:06d}.pt"
    with atomic_path(path) as tmp:
        torch.save(state, tmp)
    for old in checkpoint_paths(run)[:-keep] if keep > 0 else []:
        old.unlink(missing_ok=True)
    return path


def read_metrics(path: Path, upto: int | None = None) -> list[dict[str, Any]]:
    """Logged rows of ``metrics.jsonl`` (those at or before step ``upto`` when given)."""
    if not path.is_file():
        return []
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return [r for r in rows if upto is None or r["step"] <= upto]
