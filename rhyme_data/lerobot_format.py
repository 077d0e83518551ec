"""Our datasets in and out of LeRobot's on-disk format, version 2.1 (pyarrow and PyAV; no lerobot).

Export writes one LeRobot dataset per split and demonstrator, each a folder LeRobot's
``LeRobotDataset`` (codebase v2.1) and its viewer read::

    OUT/robot/                       robot episodes: observation.state [30], action [9],
    OUT/play-sphere-easy/            observation.ee_pos [3], rhyme.action_noise [9]
    OUT/paired-sphere-easy/ ...      demonstrator clips: observation.state [30], observation.agents [6]
    OUT/eval-robot/ ...
        meta/info.json               codebase_version "v2.1", fps 12.5, features, paths
        meta/episodes.jsonl          {"episode_index", "tasks", "length", "rhyme": {path, attrs}}
        meta/episodes_stats.jsonl    per-episode min / max / mean / std / count of each feature
        meta/tasks.jsonl             {"task_index", "task"}: the 7 kitchen tasks
        data/chunk-000/episode_000000.parquet   one row per frame, task_index = the current task
        videos/chunk-000/observation.images.overview/episode_000000.mp4   H.264, yuv420p

Numbers round-trip exactly; frames go through H.264 (``VIDEO_CRF``) and come back within a
few grey levels (measured in ``tests/test_lerobot_format.py`` and docs/DATASETS.md).

Import (``rhyme_data.lerobot_import``) reads such folders back (every split, our attributes
included), or a LeRobot dataset from elsewhere as robot episodes: ``observation.state`` -> states, ``action`` -> actions,
the first camera -> frames, and each episode's tasks from its metadata (names of kitchen
tasks) or a labels file like the HDF5 importer's. Versions 2.0 and 2.1 (one parquet and one
MP4 per episode, ``meta/episodes.jsonl``) and 3.0 (many episodes per file, located by
``meta/episodes/*/*.parquet``: ``data/chunk_index``, ``data/file_index``,
``videos/<camera>/{chunk_index, file_index, from_timestamp}``) are read; others are refused.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from rhyme_data.dataset import (
    CARD,
    FormatError,
    KitchenDataset,
    all_episodes,
)
from sim.constants import CONTROL_HZ
from sim.tasks import TASK_NAMES

CODEBASE_VERSION = "v2.1"
READABLE_VERSIONS = ("v2.0", "v2.1", "v3.0")
VIDEO_CRF = 12  # x264 quality of exported frames (lower: closer, larger)
CAMERA = "observation.images.overview"
DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
VIDEO_PATH = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
CHUNK = 1000
# our array -> LeRobot feature (frames are the video feature)
FEATURES = {
    "states": "observation.state",
    "actions": "action",
    "ee": "observation.ee_pos",
    "action_noise": "rhyme.action_noise",
    "agents": "observation.agents",
}


def pyarrow_modules():
    """pyarrow and its parquet module, or a FormatError that names the extra to install."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:  # pragma: no cover - an optional extra
        raise FormatError("LeRobot's format needs pyarrow: pip install -e '.[lerobot]'") from None
    return pa, pq


def _stats(values: np.ndarray) -> dict[str, list]:
    flat = values.reshape(len(values), -1).astype(np.float64)
    return {
        "min": flat.min(0).tolist(),
        "max": flat.max(0).tolist(),
        "mean": flat.mean(0).tolist(),
        "std": flat.std(0).tolist(),
        "count": [len(values)],
    }


def _image_stats(frames: np.ndarray) -> dict[str, list]:
    """Per-channel stats in [0, 1], shaped [3, 1, 1] as LeRobot keeps them."""
    x = frames.astype(np.float64) / 255.0
    per = {
        "min": x.min((0, 1, 2)),
        "max": x.max((0, 1, 2)),
        "mean": x.mean((0, 1, 2)),
        "std": x.std((0, 1, 2)),
    }
    out: dict[str, list] = {k: v.reshape(3, 1, 1).tolist() for k, v in per.items()}
    out["count"] = [len(frames)]
    return out


def _frame_tasks(segments: list, n: int, task_index: dict[str, int]) -> np.ndarray:
    """The task each frame belongs to (its segment's; the last one where segments overlap)."""
    out = np.zeros(n, dtype=np.int64)
    for task, start, end in segments:
        out[int(start) : int(end)] = task_index.get(task, 0)
    return out


def _write_dataset(folder: Path, episodes: list, fps: float, progress: Callable[[int], None] | None) -> None:
    pa, pq = pyarrow_modules()
    from rhyme_data.video import write_video

    task_index = {t: i for i, t in enumerate(TASK_NAMES)}
    (folder / "meta").mkdir(parents=True, exist_ok=True)
    meta_lines, stats_lines, features = [], [], {}
    total = 0
    for i, ep in enumerate(episodes):
        arrays = {name: ep[name] for name in ep.group.array_keys()}
        frames = arrays.pop("frames")
        n = len(frames)
        chunk = i // CHUNK
        columns: dict[str, Any] = {}
        stats: dict[str, Any] = {}
        for ours, value in arrays.items():
            feature = FEATURES.get(ours, f"rhyme.{ours}")
            flat = value.reshape(n, -1).astype(np.float32)
            columns[feature] = pa.array(list(flat), type=pa.list_(pa.float32(), flat.shape[1]))
            features[feature] = {
                "dtype": "float32",
                "shape": [flat.shape[1]],
                "names": None,
                "rhyme_array": ours,
                "rhyme_shape": list(value.shape[1:]),
            }
            stats[feature] = _stats(flat)
        frame_index = np.arange(n, dtype=np.int64)
        columns["timestamp"] = pa.array((frame_index / fps).astype(np.float32))
        columns["frame_index"] = pa.array(frame_index)
        columns["episode_index"] = pa.array(np.full(n, i, dtype=np.int64))
        columns["index"] = pa.array(np.arange(total, total + n, dtype=np.int64))
        columns["task_index"] = pa.array(_frame_tasks(ep.segments, n, task_index))
        for name in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
            stats[name] = _stats(np.asarray(columns[name]).reshape(n, 1))
        path = folder / DATA_PATH.format(episode_chunk=chunk, episode_index=i)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.table(columns), path)
        video = folder / VIDEO_PATH.format(episode_chunk=chunk, video_key=CAMERA, episode_index=i)
        write_video(video, frames, fps=fps, crf=VIDEO_CRF)
        stats[CAMERA] = _image_stats(frames)
        attrs = {k: v for k, v in dict(ep.group.attrs).items() if k != "complete"}
        meta_lines.append(
            {
                "episode_index": i,
                "tasks": list(ep.tasks),
                "length": n,
                "rhyme": {"path": ep.path, "attrs": attrs},
            }
        )
        stats_lines.append({"episode_index": i, "stats": stats})
        total += n
        if progress is not None:
            progress(1)
    h, w = (episodes[0].group["frames"].shape[1:3]) if episodes else (0, 0)
    features[CAMERA] = {
        "dtype": "video",
        "shape": [int(h) - int(h) % 2, int(w) - int(w) % 2, 3],
        "names": ["height", "width", "channels"],
        "info": {"video.fps": fps, "video.codec": "h264", "video.pix_fmt": "yuv420p", "has_audio": False},
    }
    for name, dtype in (
        ("timestamp", "float32"),
        ("frame_index", "int64"),
        ("episode_index", "int64"),
        ("index", "int64"),
        ("task_index", "int64"),
    ):
        features[name] = {"dtype": dtype, "shape": [1], "names": None}
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": "franka",
        "total_episodes": len(episodes),
        "total_frames": total,
        "total_tasks": len(TASK_NAMES),
        "total_videos": len(episodes),
        "total_chunks": -(-len(episodes) // CHUNK),
        "chunks_size": CHUNK,
        "fps": fps,
        "splits": {"train": f"0:{len(episodes)}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH,
        "features": features,
    }
    (folder / "meta" / "info.json").write_text(json.dumps(info, indent=2))
    (folder / "meta" / "episodes.jsonl").write_text("".join(json.dumps(m) + "\n" for m in meta_lines))
    (folder / "meta" / "episodes_stats.jsonl").write_text("".join(json.dumps(m) + "\n" for m in stats_lines))
    (folder / "meta" / "tasks.jsonl").write_text(
        "".join(json.dumps({"task_index": i, "task": t}) + "\n" for i, t in enumerate(TASK_NAMES))
    )


def dataset_name(split: str, demonstrator: str | None) -> str:
    return "robot" if split == "robot" else f"{split}-{demonstrator}"


def export_lerobot(
    dataset: str | Path, out: str | Path, progress: Callable[[int], None] | None = None
) -> dict:
    """One LeRobot v2.1 dataset per split and demonstrator under ``out``; returns their episode counts."""
    ds = KitchenDataset(dataset)
    out = Path(out)
    groups: dict[str, list] = {}
    for split, demo, ep in all_episodes(ds):
        groups.setdefault(dataset_name(split, demo), []).append(ep)
    fps = float(ds.card.get("control_hz", CONTROL_HZ))
    for name, episodes in groups.items():
        _write_dataset(out / name, episodes, fps, progress)
    (out / CARD).write_text(json.dumps(ds.card, indent=2))  # our card, so an import restores it
    return {name: len(eps) for name, eps in groups.items()}
