"""Datasets through LeRobot's v2.1 format: ours -> LeRobot -> ours (numbers exact, frames
within the codec's loss), the layout LeRobot reads, a LeRobot dataset from elsewhere, and
the versions it cannot read."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from rhyme_cli import app
from rhyme_data.dataset import FormatError, KitchenDataset, all_episodes
from rhyme_data.lerobot_import import import_lerobot
from rhyme_data.video import write_video


def test_ours_to_lerobot_and_back(tiny_dataset: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "lerobot"
    r = runner.invoke(app, ["data", "export", str(tiny_dataset), "--format", "lerobot", "--out", str(out)])
    assert r.exit_code == 0, r.output
    info = json.loads((out / "robot" / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v2.1" and info["fps"] == 12.5 and info["total_episodes"] == 3
    assert info["features"]["observation.state"]["shape"] == [30] and info["features"]["action"]["shape"] == [
        9
    ]
    table = pq.read_table(out / "robot" / "data" / "chunk-000" / "episode_000000.parquet")
    assert {
        "observation.state",
        "action",
        "timestamp",
        "frame_index",
        "episode_index",
        "index",
        "task_index",
    } <= set(table.column_names)
    assert (
        out / "robot" / "videos" / "chunk-000" / "observation.images.overview" / "episode_000000.mp4"
    ).is_file()
    assert len((out / "robot" / "meta" / "episodes_stats.jsonl").read_text().splitlines()) == 3
    back = tmp_path / "back"
    r = runner.invoke(app, ["data", "import-robot", str(out), "--format", "lerobot", "--out", str(back)])
    assert r.exit_code == 0, r.output
    before = {ep.path: ep for _, _, ep in all_episodes(KitchenDataset(tiny_dataset))}
    after = {ep.path: ep for _, _, ep in all_episodes(KitchenDataset(back))}
    assert set(before) == set(after)
    errors = []
    for path, ep in before.items():
        assert dict(after[path].group.attrs) == dict(ep.group.attrs), path
        for name in ep.group.array_keys():
            a, b = ep[name], after[path][name]
            assert a.shape == b.shape and a.dtype == b.dtype, (path, name)
            if name == "frames":
                errors.append(np.abs(a.astype(np.int16) - b.astype(np.int16)).ravel())
            else:
                assert np.array_equal(a, b), (path, name)
    error = np.concatenate(errors)
    assert error.mean() < 3.0  # H.264 at crf 12: measured 1.4 grey levels on average (docs/DATASETS.md)


def _lerobot_folder(
    folder: Path, version: str = "v2.1", tasks: list[str] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """A LeRobot dataset as LeRobot writes it: a 7-d arm, one 48 x 64 camera."""
    rng = np.random.default_rng(0)
    (folder / "meta").mkdir(parents=True)
    n = 20
    state = rng.standard_normal((n, 7)).astype(np.float32)
    action = rng.standard_normal((n, 7)).astype(np.float32)
    pq_path = folder / "data" / "chunk-000" / "episode_000000.parquet"
    pq_path.parent.mkdir(parents=True)
    table = pa.table(
        {
            "observation.state": pa.array(list(state), type=pa.list_(pa.float32(), 7)),
            "action": pa.array(list(action), type=pa.list_(pa.float32(), 7)),
            "timestamp": pa.array(np.arange(n, dtype=np.float32) / 10),
            "frame_index": pa.array(np.arange(n)),
            "episode_index": pa.array(np.zeros(n, dtype=np.int64)),
        }
    )
    pq.write_table(table, pq_path)
    write_video(
        folder / "videos" / "chunk-000" / "observation.images.front" / "episode_000000.mp4",
        rng.integers(0, 255, (n, 48, 64, 3), dtype=np.uint8),
        fps=10,
    )
    info = {
        "codebase_version": version,
        "fps": 10,
        "chunks_size": 1000,
        "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        "video_path": "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4",
        "features": {
            "observation.state": {"dtype": "float32", "shape": [7]},
            "action": {"dtype": "float32", "shape": [7]},
            "observation.images.front": {
                "dtype": "video",
                "shape": [48, 64, 3],
                "names": ["height", "width", "channels"],
            },
        },
    }
    (folder / "meta" / "info.json").write_text(json.dumps(info))
    line = {"episode_index": 0, "tasks": tasks or ["pick up the cube"], "length": n}
    (folder / "meta" / "episodes.jsonl").write_text(json.dumps(line) + "\n")
    return state, action


def test_a_lerobot_dataset_from_elsewhere_imports_as_robot_episodes(tmp_path: Path) -> None:
    state, action = _lerobot_folder(tmp_path / "so100")
    with pytest.raises(FormatError, match="not kitchen tasks"):  # its own language tasks need a labels file
        import_lerobot(tmp_path / "so100", tmp_path / "ds")
    (tmp_path / "labels.json").write_text(json.dumps({"episode_0": {"tasks": ["microwave"]}}))
    assert import_lerobot(tmp_path / "so100", tmp_path / "ds", tmp_path / "labels.json") == {"robot": 1}
    ep = next(KitchenDataset(tmp_path / "ds").episodes("robot"))
    assert np.array_equal(ep["states"], state) and np.array_equal(ep["actions"], action)
    assert ep["frames"].shape == (20, 48, 48, 3) and ep.tasks == ["microwave"]  # centre-cropped square


@pytest.mark.parametrize(
    ("version", "message"),
    [
        ("v4.0", "codebase_version 'v4.0' is not supported"),
        ("v1.6", "codebase_version 'v1.6' is not supported"),
    ],
)
def test_unsupported_versions_and_broken_folders_are_named(
    tmp_path: Path, version: str, message: str
) -> None:
    _lerobot_folder(tmp_path / "ds", version=version, tasks=["kettle"])
    with pytest.raises(FormatError, match=message):
        import_lerobot(tmp_path / "ds", tmp_path / "out")
    with pytest.raises(FormatError, match="no LeRobot dataset"):
        import_lerobot(tmp_path / "out", tmp_path / "out2")
    _lerobot_folder(tmp_path / "gone", tasks=["kettle"])
    for video in (tmp_path / "gone" / "videos").rglob("*.mp4"):
        video.unlink()
    with pytest.raises(FormatError, match="video is missing"):
        import_lerobot(tmp_path / "gone", tmp_path / "out3")


@pytest.mark.slow
def test_models_trained_on_a_lerobot_import_serve_act(tiny_dataset: Path, tmp_path: Path) -> None:
    """No kitchen code path for the data: tiny -> LeRobot -> imported -> encoder, policy -> /act."""
    import io

    from fastapi.testclient import TestClient

    from rhyme_data.lerobot_format import export_lerobot
    from server.app import create_app
    from server.settings import Settings
    from training.encoder.config import preset as encoder_preset
    from training.encoder.trainer import train as train_encoder
    from training.policy.config import preset as policy_preset
    from training.policy.trainer import train as train_policy

    export_lerobot(tiny_dataset, tmp_path / "lerobot")
    data = tmp_path / "imported"
    import_lerobot(tmp_path / "lerobot", data)
    train_encoder(encoder_preset("tiny"), data, "sphere-easy", tmp_path / "enc", progress=False)
    cfg = policy_preset("tiny", mode="xskill+whiten", steps=4, checkpoint_every=2)
    train_policy(cfg, data, tmp_path / "enc", "sphere-easy", tmp_path / "pol", progress=False)
    prompt = next(KitchenDataset(data).episodes("eval", "sphere-easy"))["frames"]
    video = write_video(tmp_path / "prompt.mp4", prompt).read_bytes()
    settings = Settings(
        store_dir=tmp_path / "store", encoder_run=tmp_path / "enc", policy_run=tmp_path / "pol"
    )
    with TestClient(create_app(settings)) as c:
        r = c.post("/act", files={"video": ("p.mp4", io.BytesIO(video))}, data={"max_steps": "16"})
    assert r.status_code == 200, r.text
    assert np.asarray(r.json()["actions"]).shape == (16, 9)


def _lerobot_v3_folder(folder: Path) -> tuple[np.ndarray, list[np.ndarray]]:
    """LeRobot v3.0: two episodes in one data file and one video file, located by meta/episodes."""
    rng = np.random.default_rng(1)
    lengths = (12, 8)
    n = sum(lengths)
    state = rng.standard_normal((n, 6)).astype(np.float32)
    episode = np.repeat(np.arange(2), lengths)
    data = folder / "data" / "chunk-000" / "file-000.parquet"
    data.parent.mkdir(parents=True)
    pq.write_table(
        pa.table(
            {
                "observation.state": pa.array(list(state), type=pa.list_(pa.float32(), 6)),
                "action": pa.array(list(state[:, :3]), type=pa.list_(pa.float32(), 3)),
                "episode_index": pa.array(episode.astype(np.int64)),
                "index": pa.array(np.arange(n, dtype=np.int64)),
            }
        ),
        data,
    )
    frames = np.zeros((n, 32, 32, 3), np.uint8)
    frames[..., 1] = (np.arange(n) * 10)[:, None, None]  # each frame its own grey level
    write_video(
        folder / "videos" / "observation.images.top" / "chunk-000" / "file-000.mp4", frames, fps=10, crf=0
    )
    meta = folder / "meta" / "episodes" / "chunk-000" / "file-000.parquet"
    meta.parent.mkdir(parents=True)
    key = "videos/observation.images.top"
    pq.write_table(
        pa.table(
            {
                "episode_index": [0, 1],
                "tasks": [["kettle"], ["microwave", "kettle"]],
                "length": list(lengths),
                "dataset_from_index": [0, 12],
                "dataset_to_index": [12, 20],
                "data/chunk_index": [0, 0],
                "data/file_index": [0, 0],
                f"{key}/chunk_index": [0, 0],
                f"{key}/file_index": [0, 0],
                f"{key}/from_timestamp": [0.0, 1.2],
                f"{key}/to_timestamp": [1.2, 2.0],
            }
        ),
        meta,
    )
    info = {
        "codebase_version": "v3.0",
        "fps": 10,
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
        "features": {
            "observation.state": {"dtype": "float32", "shape": [6]},
            "action": {"dtype": "float32", "shape": [3]},
            "observation.images.top": {
                "dtype": "video",
                "shape": [3, 32, 32],
                "names": ["channels", "height", "width"],
            },
        },
    }
    (folder / "meta" / "info.json").write_text(json.dumps(info))
    return state, [frames[:12], frames[12:]]


def test_a_lerobot_v3_dataset_imports_episode_by_episode(tmp_path: Path) -> None:
    state, frames = _lerobot_v3_folder(tmp_path / "v3")
    assert import_lerobot(tmp_path / "v3", tmp_path / "ds") == {"robot": 2}
    eps = list(KitchenDataset(tmp_path / "ds").episodes("robot"))
    assert [e.tasks for e in eps] == [["kettle"], ["microwave", "kettle"]]
    assert np.array_equal(eps[1]["states"], state[12:]) and eps[1]["actions"].shape == (8, 3)
    # The second episode's frames are the video's frames 12..19 (each frame has its own level).
    levels = eps[1]["frames"][..., 1].mean(axis=(1, 2))
    assert np.allclose(levels, frames[1][..., 1].mean(axis=(1, 2)), atol=3)
