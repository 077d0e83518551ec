"""LeRobot datasets read back as ours: our own exports, or a LeRobot dataset from elsewhere.

The format, its versions and what export writes: ``rhyme_data.lerobot_format``. Import reads
every split of our exports (our attributes included), or another LeRobot dataset as robot
episodes: ``observation.state`` -> states, ``action`` -> actions, the first camera ->
frames, and each episode's tasks from its metadata (names of kitchen tasks) or a labels
file like the HDF5 importer's. Versions 2.0 and 2.1 (one parquet and one MP4 per episode,
``meta/episodes.jsonl``) and 3.0 (many episodes per file, located by
``meta/episodes/*/*.parquet``) are read; others are refused.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import zarr

from rhyme_data.dataset import (
    CARD,
    STORE,
    FormatError,
    import_card,
    labelled_attrs,
    write_episode,
)
from rhyme_data.lerobot_format import CHUNK, READABLE_VERSIONS, pyarrow_modules


def _read_info(folder: Path) -> dict:
    path = folder / "meta" / "info.json"
    if not path.is_file():
        raise FormatError(f"{folder}: not a LeRobot dataset (no meta/info.json)")
    try:
        info = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise FormatError(f"{path}: not valid JSON ({exc})") from None
    version = info.get("codebase_version")
    if version not in READABLE_VERSIONS:
        raise FormatError(
            f"{folder}: LeRobot codebase_version {version!r} is not supported; this version reads "
            f"{list(READABLE_VERSIONS)}"
        )
    return info


# Offline import of the user's own files: every frame (no resampling), generous bounds.
_IMPORT_LIMITS = dict(
    max_bytes=1 << 31,
    max_frames=10**6,
    max_decoded_frames=10**6,
    max_decoded_pixels=1 << 42,
    max_decode_cpu_s=3600,
)


def _camera_size(spec: dict) -> int:
    """The square side frames are cropped to: the smaller of the camera's height and width."""
    shape, names = list(spec.get("shape", [])), list(spec.get("names") or [])
    if len(shape) != 3:
        raise FormatError(f"camera feature has shape {shape}, expected 3 dimensions")
    shape = shape[1:] if names and names[0] in ("channels", "channel", "c") else shape[:2]
    return int(min(shape))


def _decode_all(path: Path, size: int) -> np.ndarray:
    from rhyme_data.video_decode import VideoError, VideoLimits, decode_video

    if not path.is_file():
        raise FormatError(f"{path}: the episode's video is missing")
    try:
        return decode_video(path.read_bytes(), size, VideoLimits(fps=0, **_IMPORT_LIMITS), path.name)
    except VideoError as exc:
        raise FormatError(f"{path}: {exc}") from None


def _episode_rows(folder: Path, info: dict) -> list[dict]:
    """Per-episode metadata: ``meta/episodes.jsonl`` (v2.x) or ``meta/episodes/*/*.parquet`` (v3.0)."""
    if info["codebase_version"].startswith("v2"):
        path = folder / "meta" / "episodes.jsonl"
        if not path.is_file():
            raise FormatError(f"{folder}: no meta/episodes.jsonl")
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    _, pq = pyarrow_modules()
    files = sorted((folder / "meta" / "episodes").glob("*/*.parquet"))
    if not files:
        raise FormatError(f"{folder}: no meta/episodes/*/*.parquet (v3.0 episode metadata)")
    rows = [row for f in files for row in pq.read_table(f).to_pylist()]
    return sorted(rows, key=lambda r: int(r["episode_index"]))


class _Files:
    """Parquet tables and decoded videos of a v3.0 dataset, each read once."""

    def __init__(self, size: int) -> None:
        self.size, self.tables, self.videos = size, {}, {}

    def table(self, path: Path):
        if path not in self.tables:
            _, pq = pyarrow_modules()
            if not path.is_file():
                raise FormatError(f"{path}: the data file is missing")
            self.tables[path] = pq.read_table(path)
        return self.tables[path]

    def video(self, path: Path) -> np.ndarray:
        if path not in self.videos:
            self.videos[path] = _decode_all(path, self.size)
        return self.videos[path]


def _episode_arrays(
    folder: Path, info: dict, meta: dict, camera: str, files: _Files
) -> dict[str, np.ndarray]:
    features = info.get("features", {})
    i = int(meta["episode_index"])
    if info["codebase_version"].startswith("v2"):
        chunk = i // int(info.get("chunks_size", CHUNK))
        table = files.table(folder / info["data_path"].format(episode_chunk=chunk, episode_index=i))
        video = folder / info["video_path"].format(episode_chunk=chunk, video_key=camera, episode_index=i)
        frames = files.video(video)
    else:
        data = folder / info["data_path"].format(
            chunk_index=meta["data/chunk_index"], file_index=meta["data/file_index"]
        )
        table = files.table(data)
        import pyarrow.compute as pc

        table = table.filter(pc.equal(table["episode_index"], i))
        key = f"videos/{camera}"
        video = folder / info["video_path"].format(
            video_key=camera, chunk_index=meta[f"{key}/chunk_index"], file_index=meta[f"{key}/file_index"]
        )
        start = int(round(float(meta[f"{key}/from_timestamp"]) * float(info["fps"])))
        frames = files.video(video)[start : start + len(table)]
    arrays: dict[str, np.ndarray] = {"frames": frames}
    for feature, spec in features.items():
        if spec.get("dtype") != "float32" or feature not in table.column_names:
            continue
        ours = spec.get("rhyme_array") or {"observation.state": "states", "action": "actions"}.get(feature)
        if ours is None:
            continue
        values = np.asarray(table[feature].to_pylist(), dtype=np.float32)
        shape = spec.get("rhyme_shape")
        arrays[ours] = values.reshape(len(values), *shape) if shape else values
    lengths = {k: len(v) for k, v in arrays.items()}
    if len(set(lengths.values())) != 1:
        raise FormatError(f"{folder}: episode {i} has arrays of different lengths {lengths}")
    return arrays


def _read_dataset(folder: Path, labels: dict | None) -> list[tuple[str, dict[str, np.ndarray], dict]]:
    """(our path, arrays, attrs) of every episode of one LeRobot dataset folder."""
    info = _read_info(folder)
    features = info.get("features", {})
    cameras = [k for k, v in features.items() if v.get("dtype") in ("video", "image")]
    if not cameras:
        raise FormatError(f"{folder}: no camera feature (dtype video or image)")
    if features[cameras[0]]["dtype"] != "video":
        raise FormatError(f"{folder}: images stored in parquet are not read yet; export them as video")
    files = _Files(_camera_size(features[cameras[0]]))
    out = []
    for meta in _episode_rows(folder, info):
        i = int(meta["episode_index"])
        arrays = _episode_arrays(folder, info, meta, cameras[0], files)
        if "rhyme" in meta:
            path, attrs = meta["rhyme"]["path"], dict(meta["rhyme"]["attrs"])
        else:
            tasks = (labels or {}).get(f"episode_{i}", {}).get("tasks") or list(meta.get("tasks") or [])
            hint = f'; give a labels file {{"episode_{i}": {{"tasks": [...]}}}}'
            attrs = labelled_attrs(tasks, len(arrays["frames"]), f"{folder}: episode {i}", hint=hint)
            path = f"robot/ep_{i:06d}"
        out.append((path, arrays, attrs))
    return out


def import_lerobot(
    source: str | Path,
    out: str | Path,
    labels_file: str | Path | None = None,
    progress: Callable[[int], None] | None = None,
) -> dict:
    """A dataset directory from a LeRobot dataset folder, or from a folder of them (our export)."""
    source, out = Path(source), Path(out)
    labels = json.loads(Path(labels_file).read_text()) if labels_file else None
    folders = (
        [source]
        if (source / "meta").is_dir()
        else sorted(p for p in source.iterdir() if (p / "meta").is_dir())
    )
    if not folders:
        raise FormatError(f"{source}: no LeRobot dataset (a folder with meta/info.json, or folders of them)")
    out.mkdir(parents=True, exist_ok=True)
    root = zarr.open_group(str(out / STORE), mode="a")
    counts: dict[str, int] = {}
    image_size = None
    for folder in folders:
        for path, arrays, attrs in _read_dataset(folder, labels):
            write_episode(root, path, arrays, attrs)
            split = path.split("/")[0]
            counts[split] = counts.get(split, 0) + 1
            image_size = image_size or int(arrays["frames"].shape[1])
            if progress is not None:
                progress(1)
    card_file = source / CARD  # our own export carries our card
    card = json.loads(card_file.read_text()) if card_file.is_file() else import_card(out, source, image_size)
    (out / CARD).write_text(json.dumps(card, indent=2))
    return counts
