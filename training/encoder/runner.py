"""Inference with a trained encoder: ``EncoderRunner.load(run)``, then ``embed(frames)``.

The encoder's side of the inference boundary, beside ``training.policy.runner.PolicyRunner``:
the service, the SDK's examples and the tests load phi through this, never through the
trainer. ``embed`` may be called from several threads (eval mode, no state).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from training.encoder.config import EncoderConfig
from training.encoder.embed import embed_video
from training.encoder.model import Encoder
from training.encoder.trainer import load_encoder


class EncoderRunner:
    def __init__(self, model: Encoder, step: int, path: Path, meta: dict[str, Any]) -> None:
        self.model = model.eval()
        self.cfg: EncoderConfig = model.cfg
        self.step = step
        self.path = path
        self.meta = meta  # the run's config.json (its demonstrator, data...), {} if absent

    @classmethod
    def load(cls, run: str | Path, checkpoint: str | Path | None = None) -> EncoderRunner:
        """The latest (or the named) checkpoint of an encoder run; FileNotFoundError without one."""
        model, _, step = load_encoder(run, checkpoint)
        try:
            meta = json.loads((Path(run) / "config.json").read_text())
        except (OSError, ValueError):
            meta = {}
        return cls(model, step, Path(run), meta if isinstance(meta, dict) else {})

    @property
    def dim(self) -> int:
        return int(self.cfg.dim)

    @property
    def image_size(self) -> int:
        """Frames are resized to this, then centre-cropped by phi."""
        return int(self.cfg.resize)

    @property
    def demonstrator(self) -> str | None:
        return self.meta.get("demonstrator")

    def embed(self, frames: np.ndarray) -> np.ndarray:
        """phi of every frame of a uint8 video ``[T, H, W, 3]`` -> float32 ``[T, D]`` (unit rows)."""
        return embed_video(self.model, frames)
