"""A robot that is not the kitchen's: a robomimic file with a 12-d state and 4-d actions and a
folder of human videos train the tiny encoder and policy, and the service drives it through
sessions (and says why /act, a kitchen rollout, is not for it)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from fastapi.testclient import TestClient

from rhyme_data.hdf5_format import import_hdf5
from rhyme_data.video import write_video
from rhyme_data.video_import import import_videos
from server.app import create_app
from server.settings import Settings
from training.encoder.config import preset as encoder_preset
from training.encoder.trainer import train as train_encoder
from training.policy.config import preset as policy_preset
from training.policy.runner import PolicyRunner
from training.policy.trainer import train as train_policy

STATE, ACTION = 12, 4


@pytest.fixture(scope="module")
def foreign(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("foreign")
    rng = np.random.default_rng(0)
    with h5py.File(tmp / "lab.hdf5", "w") as f:
        for i in range(4):
            g = f.create_group(f"data/demo_{i}")
            g["actions"] = rng.standard_normal((48, ACTION)).astype(np.float32)
            g["obs/qpos"] = rng.standard_normal((48, STATE)).astype(np.float32)
            g["obs/agentview_image"] = rng.integers(0, 255, (48, 32, 32, 3), dtype=np.uint8)
    (tmp / "labels.json").write_text(
        json.dumps({f"demo_{i}": {"tasks": ["microwave", "kettle"]} for i in range(4)})
    )
    data = tmp / "ds"
    import_hdf5(tmp / "lab.hdf5", data, tmp / "labels.json")
    videos = tmp / "videos"
    videos.mkdir()
    rows = []
    for i in range(6):
        write_video(videos / f"h{i}.mp4", rng.integers(0, 255, (30, 32, 32, 3), dtype=np.uint8))
        rows.append({"file": f"h{i}.mp4", "tasks": ["microwave", "kettle"][i % 2]})
    (tmp / "video_labels.json").write_text(json.dumps(rows))
    assert import_videos(videos, tmp / "video_labels.json", "human", data).to_dict()["imported"] == 6
    train_encoder(encoder_preset("tiny"), data, "human", tmp / "enc", progress=False)
    cfg = policy_preset("tiny", mode="xskill+whiten", steps=4, checkpoint_every=2)
    train_policy(cfg, data, tmp / "enc", "human", tmp / "pol", progress=False)
    return {"data": data, "encoder": tmp / "enc", "policy": tmp / "pol", "video": videos / "h0.mp4"}


def test_the_policy_takes_its_sizes_from_the_data(foreign: dict[str, Path]) -> None:
    runner = PolicyRunner.load(foreign["policy"])
    assert (runner.cfg.obs_dim, runner.cfg.action_dim) == (STATE, ACTION)


def test_the_service_drives_it_through_sessions(foreign: dict[str, Path], tmp_path: Path) -> None:
    settings = Settings(
        store_dir=tmp_path / "store", encoder_run=foreign["encoder"], policy_run=foreign["policy"]
    )
    video = foreign["video"].read_bytes()
    with TestClient(create_app(settings)) as c:
        created = c.post("/act/sessions", files={"video": ("h0.mp4", io.BytesIO(video))})
        assert created.status_code == 201, created.text
        sid = created.json()["session_id"]
        step = c.post(f"/act/sessions/{sid}/step", json={"observation": [0.0] * STATE})
        assert step.status_code == 200 and np.asarray(step.json()["actions"]).shape[1] == ACTION
        wrong = c.post(f"/act/sessions/{sid}/step", json={"observation": [0.0] * 30})
        assert wrong.status_code == 422 and "must have 12 values" in wrong.json()["detail"]
        act = c.post("/act", files={"video": ("h0.mp4", io.BytesIO(video))})
        assert act.status_code == 409 and "/act/sessions" in act.json()["detail"]
