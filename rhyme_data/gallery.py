"""Contact sheet of a dataset: each demonstrator (rows) doing each task (columns)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rhyme_data.dataset import KitchenDataset
from sim.compositions import CANONICAL_ORDER


def _task_frames(
    ds: KitchenDataset, split: str, demonstrator: str | None, task: str, k: int
) -> np.ndarray | None:
    """``k`` frames evenly spread over the first segment of ``task`` found in the split."""
    for ep in ds.episodes(split, demonstrator):
        for name, start, end in ep.segments:
            if name == task and end - start >= k:
                idx = np.linspace(start, end - 1, k).round().astype(int)
                return ep.group["frames"][idx[0] : idx[-1] + 1][idx - idx[0]]
    return None


def make_gallery(ds: KitchenDataset, out: str | Path, frames_per_task: int = 3) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [("robot", "robot", None)] + [(d, "play", d) for d in ds.demonstrators]
    size = ds.image_size
    blank = np.full((size, size, 3), 255, np.uint8)
    fig, axes = plt.subplots(
        len(rows),
        len(CANONICAL_ORDER),
        figsize=(1.15 * frames_per_task * len(CANONICAL_ORDER), 1.3 * len(rows)),
    )
    for r, (label, split, demo) in enumerate(rows):
        for c, task in enumerate(CANONICAL_ORDER):
            frames = _task_frames(ds, split, demo, task, frames_per_task)
            strip = np.concatenate(list(frames) if frames is not None else [blank] * frames_per_task, axis=1)
            ax = axes[r, c]
            ax.imshow(strip)
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(task, fontsize=9)
            if c == 0:
                ax.set_ylabel(label, fontsize=9)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out
