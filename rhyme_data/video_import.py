"""A folder of demonstrator videos (people, another robot) into a dataset's play or eval split.

``rhyme data import-videos DIR --labels FILE --demonstrator NAME --out DATASET``

Labels, one row per video (``rhyme_data.labels``: CSV ``file,tasks[,split]`` or JSON rows).
``split`` is ``play`` (default: unlabelled play for the encoder and the clip store; the task
labels serve evaluation only) or ``eval`` (a prompt). Each video is decoded by the service's
decoder (``rhyme_data.video_decode``: resampled to 12.5 Hz, centre-cropped and resized to the
dataset's image size) into ``play/NAME/clip_NNNNNN`` or ``eval/NAME/prompt_NNNNNN`` with the
attributes ``tasks``, ``segments`` (a play clip's tasks all span it, as the sphere-hard
clips' simultaneous tasks do; a prompt's tasks split it evenly unless ``segments`` are
given), ``source`` (the file name) and ``sha256`` (of the file).

Nothing is imported twice: a video whose content is already in the dataset is skipped.
Each video is written completely (``write_episode``'s ``complete`` flag) and then recorded
in ``card.json`` before the next one starts, so an interrupted import keeps what it wrote
and a rerun goes on from there. Every video or row that is not imported is reported with
the reason: no labels row, a row without a video, an unknown task, the same video twice,
a file that does not decode.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import zarr

from rhyme_common.atomic import write_text_atomic
from rhyme_data.dataset import CARD, STORE, even_segments, import_card, write_episode
from rhyme_data.labels import LabelRow, read_labels
from rhyme_data.video_decode import VideoError, VideoLimits, decode_video
from sim.tasks import TASK_NAMES

VIDEO_SUFFIXES = (".mp4", ".webm", ".mkv", ".mov", ".avi", ".gif")
SPLITS = {"play": "clip", "eval": "prompt"}
# Offline, the files are the user's own: longer videos than an upload may be, same decoder.
IMPORT_LIMITS = VideoLimits(
    max_bytes=1 << 31,
    max_frames=30_000,
    max_decoded_frames=500_000,
    max_decoded_pixels=1 << 40,
    max_decode_cpu_s=3600.0,
)


@dataclass
class ImportReport:
    imported: list[str] = field(default_factory=list)  # group paths written now
    already: list[str] = field(default_factory=list)  # files whose content was imported before
    refused: list[dict[str, str]] = field(default_factory=list)  # {"file", "why"}

    def to_dict(self) -> dict:
        return {
            "imported": len(self.imported),
            "already_imported": len(self.already),
            "refused": self.refused,
        }


def _problem(row: LabelRow) -> str | None:
    unknown = [t for t in row.tasks if t not in TASK_NAMES]
    if not row.tasks:
        return "no tasks in its labels row"
    if unknown:
        return f"unknown tasks {unknown}; the tasks are {list(TASK_NAMES)}"
    if row.split not in SPLITS:
        return f"unknown split {row.split!r}; use play or eval"
    return None


def _segments(row: LabelRow, n: int) -> list[list]:
    if row.segments is not None:
        return [[str(t), int(a), int(b)] for t, a, b in row.segments]
    if row.split == "play":  # a clip's tasks happen over all of it
        return [[t, 0, n] for t in row.tasks]
    return even_segments(row.tasks, n)


def _load_card(out: Path, folder: Path, demonstrator: str, image_size: int | None) -> dict:
    card = import_card(out, folder, image_size)
    if image_size is not None and int(card["image_size"]) != image_size:
        raise ValueError(f"{out} holds {card['image_size']} px frames; --image-size {image_size} differs")
    for key in ("demonstrators", "eval_demonstrators"):
        if demonstrator not in card.setdefault(key, []):
            card[key].append(demonstrator)
    card.setdefault("imported", {})
    return card


def _save_card(out: Path, card: dict) -> None:
    write_text_atomic(out / CARD, json.dumps(card, indent=2))  # a crash leaves the old card or the new one


def import_videos(
    folder: str | Path,
    labels: str | Path,
    demonstrator: str,
    out: str | Path,
    image_size: int | None = None,
    progress: Callable[[int], None] | None = None,
) -> ImportReport:
    folder, out = Path(folder), Path(out)
    if not folder.is_dir():
        raise ValueError(f"{folder} is not a folder")
    rows = read_labels(labels)
    out.mkdir(parents=True, exist_ok=True)
    card = _load_card(out, folder, demonstrator, image_size)
    root = zarr.open_group(str(out / STORE), mode="a")
    report = ImportReport()
    videos = sorted(p.name for p in folder.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES)
    by_file: dict[str, LabelRow] = {}
    for row in rows:
        if row.file in by_file:
            report.refused.append({"file": row.file, "why": "two labels rows for one file"})
        by_file[row.file] = row
    for name in sorted(set(by_file) - set(videos)):
        report.refused.append({"file": name, "why": f"labels row names a video that is not in {folder}"})
    seen: dict[str, str] = {}
    for name in videos:
        row = by_file.get(name)
        why = "no labels row for it" if row is None else _problem(row)
        if why is None:
            data = (folder / name).read_bytes()
            digest = hashlib.sha256(data).hexdigest()
            if digest in seen:  # twice in this folder
                why = f"the same video as {seen[digest]}"
            elif digest in card["imported"]:  # by an earlier run
                seen[digest] = name
                report.already.append(name)
            else:
                seen[digest] = name
                try:
                    frames = decode_video(data, int(card["image_size"]), IMPORT_LIMITS, name)
                except VideoError as exc:
                    why = f"does not decode: {exc}"
                else:
                    split = row.split
                    parent = f"{split}/{demonstrator}"
                    index = len(list(root[parent].group_keys())) if parent in root else 0
                    path = f"{parent}/{SPLITS[split]}_{index:06d}"
                    attrs = {
                        "tasks": row.tasks,
                        "segments": _segments(row, len(frames)),
                        "seed": -1,
                        "precomplete": [],
                        "source": name,
                        "sha256": digest,
                    }
                    write_episode(root, path, {"frames": frames}, attrs)
                    card["imported"][digest] = path
                    _save_card(out, card)
                    report.imported.append(path)
        if why is not None:
            report.refused.append({"file": name, "why": why})
        if progress is not None:
            progress(1)
    _save_card(out, card)
    return report
