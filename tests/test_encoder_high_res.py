"""The reference's resolution end to end on the ``tiny`` preset: frames rendered at 128 px
for one demonstrator plus the robot, an encoder on 124 px resizes and 112 px crops (the
reference's 10 x 10 feature map) trained for 2 steps on the CPU device, then embedded and
evaluated through the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # renders a dataset

REPO = Path(__file__).resolve().parents[1]


def _rhyme(*args: str) -> subprocess.CompletedProcess:
    run = subprocess.run(
        [sys.executable, "-c", "from rhyme_cli import app; app()", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-4000:]
    return run


def test_a_128_px_dataset_trains_embeds_and_evaluates_an_encoder_at_112_px_crops(tmp_path):
    from rhyme_data.dataset import KitchenDataset
    from training.encoder.model import conv_output_size, load_encoder

    data, run = tmp_path / "data", tmp_path / "enc"
    _rhyme(
        "data", "generate", "--preset", "tiny", "--out", str(data), "--workers", "2",
        "--demonstrator", "sphere-hard", "--image-size", "128",
    )  # fmt: skip
    ds = KitchenDataset(data)
    assert ds.image_size == 128 and ds.demonstrators == ["sphere-hard"]
    assert next(iter(ds.episodes("robot"))).group["frames"].shape[1:] == (128, 128, 3)

    _rhyme(
        "encoder", "train", "--data", str(data), "--demonstrator", "sphere-hard", "--preset", "tiny",
        "--steps", "2", "--device", "cpu", "--quiet", "--out", str(run),
        "--set", "resize=124", "--set", "crop=112", "--set", "blur_sigma=[1.0, 2.0]",
    )  # fmt: skip
    model, cfg, step = load_encoder(run)
    assert (cfg.resize, cfg.crop, step) == (124, 112, 2)
    assert conv_output_size(cfg.crop, cfg.cnn_kernels) == 10  # the reference's 10 x 10 map

    _rhyme("encoder", "embed", "--encoder", str(run), "--data", str(data), "--split", "robot", "--quiet")
    files = list((run / "embeddings").rglob("robot.npz"))
    assert files, list((run / "embeddings").rglob("*"))
    with np.load(files[0]) as z:
        first = z[z.files[0]]
    assert first.shape[1] == cfg.dim and np.allclose(np.linalg.norm(first, axis=1), 1, atol=1e-4)

    result = json.loads(
        _rhyme("encoder", "eval", "--encoder", str(run), "--data", str(data), "--json").stdout
    )
    hard = result["sphere-hard"]
    assert hard["queries"] > 0 and 0.0 <= hard["ot"] <= 1.0 and hard["tasks_per_query"] == 2
