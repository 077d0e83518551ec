"""On-disk dataset format: a JSON card plus one zarr (v3) store, readable with zarr alone.

::

    DIR/card.json                         what, how many, how it was made
    DIR/data.zarr/
        robot/ep_000000/                  a robot expert episode (4 tasks)
            frames  uint8  [T, H, W, 3]   camera ``card["camera"]``, one per control step
            states  float32 [T, 30]       D4RL qpos layout, the observation before each action
            actions float32 [T, 9]        absolute joint-position targets
            ee      float32 [T, 3]        end-effector site position (for reference)
        play/<demonstrator>/clip_000000/  short demonstrator clip: one task (sphere-hard: two at once)
            frames, states, agents float32 [T, 2, 3] (sphere centres; parked far away when unused)
        paired/<demonstrator>/ep_000000/  the demonstrator doing robot episode ep_000000's composition
        eval/<demonstrator>/prompt_000000/  long-horizon prompt of a held-out composition

Every episode group's attributes: ``tasks`` (in order), ``segments`` (``[task, start,
end)`` frame ranges; simultaneous tasks share a range), ``seed`` and ``complete`` (set
last: a group without it is an interrupted write that a rerun redoes). Task labels of
play clips are for evaluation only; training code must not read them.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zarr

CARD = "card.json"
STORE = "data.zarr"
SPLITS = ("robot", "play", "paired", "eval")
GROUP_PREFIX = {"robot": "ep", "play": "clip", "paired": "ep", "eval": "prompt"}
FRAME_CHUNK = 32
# 2: DART-noisy robot episodes; 3: decimated robot meshes, expert leaves the hinge door open;
# 4: sphere demonstrators move what the kitchen couples to a dragged joint (burner plates, light)
GENERATOR_VERSION = "4"


def group_path(split: str, index: int, demonstrator: str | None = None) -> str:
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; splits are {list(SPLITS)}")
    name = f"{GROUP_PREFIX[split]}_{index:06d}"
    if split == "robot":
        return f"robot/{name}"
    if not demonstrator:
        raise ValueError(f"split {split!r} needs a demonstrator")
    return f"{split}/{demonstrator}/{name}"


def write_episode(root: zarr.Group, path: str, arrays: dict[str, np.ndarray], attrs: dict) -> None:
    """Write one episode group; ``complete`` is set only after every array is on disk."""
    if path in root:
        del root[path]
    group = root.require_group(path)
    for name, value in arrays.items():
        value = np.ascontiguousarray(value)
        chunks = (min(FRAME_CHUNK, max(1, value.shape[0])),) + value.shape[1:]
        group.create_array(name, data=value, chunks=chunks)
    group.attrs.update({**attrs, "complete": False})
    group.attrs["complete"] = True


def is_complete(root: zarr.Group, path: str) -> bool:
    return path in root and bool(root[path].attrs.get("complete", False))


class FormatError(ValueError):
    """A file that cannot be read as the format it claims, or labels that do not fit it (imports)."""


def even_segments(tasks: list[str], n_frames: int) -> list[list]:
    """``[task, start, end)`` ranges that split ``n_frames`` evenly among ``tasks``, in order."""
    edges = np.linspace(0, n_frames, len(tasks) + 1).round().astype(int)
    return [[t, int(a), int(b)] for t, a, b in zip(tasks, edges[:-1], edges[1:], strict=True)]


def labelled_attrs(
    tasks: list[str], n_frames: int, where: str, segments: list | None = None, hint: str = ""
) -> dict:
    """A foreign robot episode's attributes from its task labels (segments even unless given);
    ``FormatError`` naming ``where`` for no tasks or tasks that are not the kitchen's."""
    from sim.tasks import TASK_NAMES

    tasks = list(tasks)
    unknown = [t for t in tasks if t not in TASK_NAMES]
    if not tasks or unknown:
        raise FormatError(
            f"{where}: unknown tasks {unknown or tasks}, not kitchen tasks {list(TASK_NAMES)}{hint}"
        )
    segments = even_segments(tasks, n_frames) if segments is None else segments
    return {"tasks": tasks, "segments": segments, "seed": -1, "noise_sigma": 0.0}


def import_card(out: Path, source: str | Path, image_size: int | None) -> dict:
    """The card of a dataset being imported into: the one already in ``out``, or a new one that
    says what an import knows (no generator preset or seed; ``sources`` lists where data came from)."""
    path = Path(out) / CARD
    if path.is_file():
        card = json.loads(path.read_text())
    else:
        from sim.constants import CONTROL_HZ
        from sim.tasks import TASK_NAMES

        card = {
            "generator_version": "import",
            "image_size": image_size or 64,
            "demonstrators": [],
            "eval_demonstrators": [],
            "holdout": [],
            "tasks": list(TASK_NAMES),
            "control_hz": CONTROL_HZ,
            "status": "complete",
        }
    if str(source) not in card.setdefault("sources", []):
        card["sources"].append(str(source))
    return card


@dataclass
class Episode:
    path: str
    tasks: list[str]
    segments: list[tuple[str, int, int]]
    group: zarr.Group

    def __getitem__(self, name: str) -> np.ndarray:
        return self.group[name][:]

    def __len__(self) -> int:
        return int(self.group["frames"].shape[0])


class KitchenDataset:
    """Read access to a generated dataset directory."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        card = self.root / CARD
        if not card.is_file():
            raise FileNotFoundError(f"{self.root} is not a dataset: no {CARD}")
        self.card = json.loads(card.read_text())
        self.store = zarr.open_group(str(self.root / STORE), mode="r")

    @property
    def image_size(self) -> int:
        return int(self.card["image_size"])

    @property
    def demonstrators(self) -> list[str]:
        return list(self.card["demonstrators"])

    def episodes(self, split: str, demonstrator: str | None = None) -> Iterator[Episode]:
        """Complete episodes of a split, in index order."""
        parent = "robot" if split == "robot" else f"{split}/{demonstrator}"
        if parent not in self.store:
            return
        group = self.store[parent]
        for name in sorted(group.group_keys()):
            g = group[name]
            if not g.attrs.get("complete", False):
                continue
            segs = [(s[0], int(s[1]), int(s[2])) for s in g.attrs.get("segments", [])]
            yield Episode(f"{parent}/{name}", list(g.attrs["tasks"]), segs, g)

    def count(self, split: str, demonstrator: str | None = None) -> tuple[int, int]:
        """(episodes, frames) of a split."""
        n = frames = 0
        for ep in self.episodes(split, demonstrator):
            n += 1
            frames += len(ep)
        return n, frames

    def summary(self) -> dict:
        robot_n, robot_f = self.count("robot")
        out: dict = {"robot": {"episodes": robot_n, "frames": robot_f}}
        for split, key in (("play", "clips"), ("paired", "episodes")):
            out[split] = {}
            for d in self.demonstrators:
                n, f = self.count(split, d)
                out[split][d] = {key: n, "frames": f}
        eval_demos = self.card.get("eval_demonstrators", self.demonstrators)
        out["eval"] = {d: {"prompts": self.count("eval", d)[0]} for d in eval_demos}
        out["image_size"] = self.image_size
        out["holdout"] = self.card["holdout"]
        return out


def all_episodes(ds: KitchenDataset) -> Iterator[tuple[str, str | None, Any]]:
    """(split, demonstrator, episode) for every complete episode, robot first."""
    for ep in ds.episodes("robot"):
        yield "robot", None, ep
    for split in ("play", "paired"):
        for demo in ds.demonstrators:
            for ep in ds.episodes(split, demo):
                yield split, demo, ep
    for demo in ds.card.get("eval_demonstrators", ds.demonstrators):
        for ep in ds.episodes("eval", demo):
            yield "eval", demo, ep
