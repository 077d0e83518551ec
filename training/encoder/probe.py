"""A fixed handful of videos the trainer embeds now and then to log the alignment diagnostics.

``AlignmentProbe.from_dataset`` takes the first ``robot_episodes`` robot episodes, their
paired episodes of the demonstrator (evaluation only: the encoder never trains on them)
and the first ``clips`` play clips; ``measure(model)`` embeds them without augmentation
and returns ``knn_purity``, ``centroid_cosine``, ``paired_match``, ``prototype_overlap`` and
``prototype_span``
(``training.encoder.diagnostics``). The trainer writes one row per checkpoint to
``RUN/alignment.jsonl`` and plots ``RUN/alignment.png``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rhyme_data.dataset import KitchenDataset
from training.encoder.diagnostics import embodiment_figures, paired_match

ALIGNMENT = "alignment.jsonl"
ALIGNMENT_PLOT = "alignment.png"
ALIGNMENT_KEYS = ("knn_purity", "centroid_cosine", "paired_match", "prototype_overlap", "prototype_span")


@dataclass
class AlignmentProbe:
    robot: list[tuple[np.ndarray, list]]  # (frames [T, H, W, 3], segments)
    paired: list[tuple[np.ndarray, list]]  # the same episodes by the demonstrator (may be empty)
    clips: list[np.ndarray]  # play clips' frames

    @classmethod
    def from_dataset(
        cls, data_dir: str | Path, demonstrator: str, robot_episodes: int = 8, clips: int = 24
    ) -> AlignmentProbe:
        ds = KitchenDataset(data_dir)
        robot = list(ds.episodes("robot"))[:robot_episodes]
        by_name = {ep.path.rsplit("/", 1)[-1]: ep for ep in ds.episodes("paired", demonstrator)}
        pairs = [(r, by_name.get(r.path.rsplit("/", 1)[-1])) for r in robot]
        if any(p is None for _, p in pairs):
            pairs = []  # a dataset without complete pairs: no paired match
        play = list(ds.episodes("play", demonstrator))[:clips]
        return cls(
            robot=[(r["frames"], r.segments) for r in robot],
            paired=[(p["frames"], p.segments) for _, p in pairs],
            clips=[c["frames"] for c in play],
        )

    def measure(self, model) -> dict[str, float | None]:
        from training.encoder.embed import embed_video

        was_training = model.training
        robot = [(embed_video(model, f), s) for f, s in self.robot]
        paired = [(embed_video(model, f, embodiment="demonstrator"), s) for f, s in self.paired]
        demo = np.concatenate([embed_video(model, f, embodiment="demonstrator") for f in self.clips])
        model.train(was_training)
        robot_frames = np.concatenate([z for z, _ in robot])
        protos = model.prototypes.detach().cpu().numpy()
        figures = embodiment_figures(robot_frames, demo, protos)
        return {**figures, "paired_match": paired_match(robot, paired) if paired else None}
