"""Inference with a trained encoder: ``EncoderRunner.load(run)``, then ``embed(frames, embodiment)``.

The encoder's side of the inference boundary, beside ``training.policy.runner.PolicyRunner``:
the service, the SDK's examples and the tests load phi through this, never through the
trainer. ``embed`` may be called from several threads (eval mode, no state).

A run that whitens (``whiten`` in its ``config.json``, which a view of the run may set
otherwise than its checkpoints: ``views.py``) needs to know who recorded a video:
``embodiment`` is "robot" or a demonstrator's name, the run's own demonstrator by default.
Its statistics come from ``RUN/whitening/``, written at the end of training (or, for a view
of a run, by ``rhyme encoder view --whiten --data``); loading never fits them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from training.encoder.config import EncoderConfig
from training.encoder.embed import embed_video, run_whitens, whitening_path
from training.encoder.model import Encoder, load_encoder
from training.encoder.whitening import EmbodimentWhitening
from training.runs import RunDir


class EncoderRunner:
    def __init__(
        self,
        model: Encoder,
        step: int,
        path: Path,
        meta: dict[str, Any],
        whitening: EmbodimentWhitening | None = None,
    ) -> None:
        self.model = model.eval()
        self.cfg: EncoderConfig = model.cfg
        self.step = step
        self.path = path
        self.meta = meta  # the run's config.json (its demonstrator, data...), {} if absent
        self.whitening = whitening
        self._whitening_file = whitening_path(path, step)
        self._whitening_mtime = self._mtime()

    def _mtime(self) -> int | None:
        try:
            return self._whitening_file.stat().st_mtime_ns
        except OSError:
            return None

    def knows(self, embodiment: str) -> bool:
        """Whether videos of ``embodiment`` can be embedded; re-reads the run's whitening file if it
        changed since (``rhyme encoder whiten`` adds an embodiment to a served run)."""
        if self.whitening is None or embodiment in self.whitening.means:
            return True
        mtime = self._mtime()
        if mtime is not None and mtime != self._whitening_mtime:
            self.whitening, self._whitening_mtime = EmbodimentWhitening.load(self._whitening_file), mtime
        return embodiment in self.whitening.means

    @classmethod
    def load(cls, run: str | Path, checkpoint: str | Path | None = None) -> EncoderRunner:
        """The latest (or the named) checkpoint of an encoder run; FileNotFoundError without one."""
        model, cfg, step = load_encoder(run, checkpoint)
        try:
            meta = RunDir(run).meta()
        except ValueError:
            meta = {}
        whitening = None
        if run_whitens(run):  # loading reads the statistics, never fits them (training or a CLI step does)
            path = whitening_path(run, step)
            if not path.is_file():
                raise FileNotFoundError(
                    f"{run} whitens per embodiment but has no statistics at {path}: fit them from its "
                    f"dataset with `rhyme encoder embed --encoder {run} --data DATA`"
                )
            whitening = EmbodimentWhitening.load(path)
        return cls(model, step, Path(run), meta, whitening)

    @property
    def dim(self) -> int:
        return int(self.cfg.output_dim)

    @property
    def image_size(self) -> int:
        """Frames are resized to this, then centre-cropped by phi."""
        return int(self.cfg.resize)

    @property
    def demonstrator(self) -> str | None:
        return self.meta.get("demonstrator")

    @property
    def embodiments(self) -> list[str] | None:
        """Who this encoder can embed videos of (None: anyone, it does not whiten)."""
        return None if self.whitening is None else self.whitening.embodiments

    def embed(self, frames: np.ndarray, embodiment: str | None = None) -> np.ndarray:
        """phi of every frame of a uint8 video ``[T, H, W, 3]`` -> float32 ``[T, D]`` (unit rows).

        ``embodiment`` (default: the run's demonstrator) picks the whitening; an embodiment
        the run has no statistics for raises ``UnknownEmbodiment``.
        """
        who = embodiment or self.demonstrator or "robot"
        self.knows(who)
        z = embed_video(self.model, frames, embodiment=who)
        if self.whitening is None:
            return z
        return self.whitening.apply(z, who)
