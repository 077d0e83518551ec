"""A training run's directory, shared by every trainer: its files, checkpoints and metrics.

Layout::

    RUN/config.json                 the model's config alone: ``EncoderConfig.load`` /
                                    ``PolicyConfig.load`` read it back
    RUN/run.json                    where the run came from (data, demonstrator, encoder, ...)
    RUN/checkpoints/step_NNNNNN.pt  written atomically, the oldest pruned
    RUN/metrics.jsonl               one JSON object per logged step
    RUN/losses.png                  the loss curves

Runs written before ``run.json`` existed kept those keys inside ``config.json``; ``RunDir``
reads both layouts, and a resumed run is rewritten in the new one. This module is the one
place that knows the file names and the one place a checkpoint is read.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import torch

from rhyme_common.atomic import atomic_path, write_text_atomic
from rhyme_common.configs import Config

CONFIG = "config.json"
META = "run.json"
METRICS = "metrics.jsonl"
CHECKPOINTS = "checkpoints"

# Keys of run.json that runs before it existed wrote into config.json.
META_KEYS = frozenset(
    {"data", "demonstrator", "init", "encoder", "encoder_step", "store", "imagine_url", "view_of"}
)

C = TypeVar("C", bound=Config)


def seed_everything(seed: int, threads: int = 0) -> None:
    """Seed torch and numpy; deterministic kernels where torch has them on this device."""
    torch.manual_seed(seed)
    np.random.seed(seed)
    torch.use_deterministic_algorithms(True, warn_only=True)
    if threads > 0:
        torch.set_num_threads(threads)


DEVICES = ("auto", "cpu", "cuda")


def resolve_device(name: str = "auto") -> torch.device:
    """``auto`` -> CUDA where torch sees a GPU, else the CPU; ``cpu``; ``cuda`` or ``cuda:N``
    (refused, naming the fix, where there is none)."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name != "cpu" and not name.startswith("cuda"):
        raise ValueError(f"unknown device {name!r}; choose one of {list(DEVICES)} (or cuda:N)")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"--device {name}: torch sees no CUDA GPU here; use --device cpu (or auto)")
    return device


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


def _read_json(path: Path) -> dict[str, Any]:
    try:
        value = json.loads(path.read_text())
    except FileNotFoundError:
        return {}
    except ValueError as exc:
        raise ValueError(f"{path} is not valid JSON ({exc}): restore it or retrain the run") from None
    if not isinstance(value, dict):
        raise ValueError(f"{path} does not hold a JSON object: restore it or retrain the run")
    return value


class RunDir:
    """One run's folder: ``RunDir(path).config(EncoderConfig)``, ``.meta()``, ``.latest()``."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    @property
    def config_path(self) -> Path:
        return self.path / CONFIG

    @property
    def meta_path(self) -> Path:
        return self.path / META

    @property
    def metrics_path(self) -> Path:
        return self.path / METRICS

    @property
    def checkpoints(self) -> Path:
        return self.path / CHECKPOINTS

    def has_config(self) -> bool:
        return self.config_path.is_file()

    def config_dict(self) -> dict[str, Any]:
        """``config.json`` as saved, less the run keys an older run kept there ({} without one)."""
        return {k: v for k, v in _read_json(self.config_path).items() if k not in META_KEYS}

    def config(self, cls: type[C], default: C | None = None) -> C:
        """The run's config as ``cls``; ``default`` (or FileNotFoundError) for a run without one."""
        if not self.has_config():
            if default is not None:
                return default
            raise FileNotFoundError(f"{self.path}: no {CONFIG}; is this a training run?")
        return cls.from_dict(self.config_dict())

    def meta(self) -> dict[str, Any]:
        """``run.json``; for a run written before it existed, the run keys of ``config.json``."""
        if self.meta_path.is_file():
            return _read_json(self.meta_path)
        return {k: v for k, v in _read_json(self.config_path).items() if k in META_KEYS}

    def write(self, config: Config | dict[str, Any], meta: dict[str, Any]) -> None:
        """Write ``config.json`` (the config alone) and ``run.json`` (``meta``), each atomically."""
        self.path.mkdir(parents=True, exist_ok=True)
        values = config if isinstance(config, dict) else config.to_dict()
        mixed = sorted(set(values) & META_KEYS)
        if mixed:
            raise ValueError(f"run keys {mixed} belong in {META}, not {CONFIG}")
        write_text_atomic(self.meta_path, json.dumps(meta, indent=2) + "\n")
        write_text_atomic(self.config_path, json.dumps(values, indent=2) + "\n")

    def checkpoint_paths(self) -> list[Path]:
        return checkpoint_paths(self.path)

    def latest(self) -> Path | None:
        """The newest checkpoint, or None before the first."""
        return latest_checkpoint(self.path)

    def resume_state(self) -> dict[str, Any] | None:
        """The newest checkpoint's state, or None for a run to start afresh."""
        last = self.latest()
        return read_checkpoint(last) if last is not None else None

    def save(self, state: dict[str, Any], keep: int) -> Path:
        return save_checkpoint(self.path, state, keep)

    def metrics(self, name: str = METRICS) -> list[dict[str, Any]]:
        return read_metrics(self.path / name)

    def truncate_logs(self, step: int, *names: str) -> None:
        """Drop the rows past ``step`` (the checkpoint a run resumes from) of each JSONL log."""
        for name in names or (METRICS,):
            path = self.path / name
            rows = read_metrics(path, upto=step)
            path.write_text("".join(json.dumps(r) + "\n" for r in rows))
