"""Session fixtures for the deployment tests: a tiny encoder and policy trained through the real
CLI on the tiny dataset, a demonstrator prompt video, a manifest like ``rhyme reproduce``'s.

Test modules load this file as a plugin (``pytest_plugins = ["act_fixtures"]``) rather than
importing it, so that every module shares one copy of each session fixture (an import would
build one per module). Servers come from the ``serve`` fixture, which stops them afterwards.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from retrieval_fixtures import REPO, ServerProcess, free_port
from typer.testing import CliRunner

DEMONSTRATOR = "sphere-easy"
MODE = "xskill+whiten"  # the tiny encoder whitens per embodiment
# Reduced steps keep CI short; the service is tested, not the policy's quality.
ENCODER_STEPS = 3
POLICY_STEPS = 4


def _invoke(args: list[str]) -> None:
    from rhyme_cli import app

    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output


@pytest.fixture(scope="session")
def tiny_encoder_run(tiny_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("act-encoder") / "run"
    _invoke(
        ["encoder", "train", "--data", str(tiny_dataset), "--demonstrator", DEMONSTRATOR, "--preset", "tiny"]
        + ["--out", str(out), "--steps", str(ENCODER_STEPS), "--quiet"]
    )
    return out


@pytest.fixture(scope="session")
def tiny_policy_run(
    tiny_dataset: Path, tiny_encoder_run: Path, tmp_path_factory: pytest.TempPathFactory
) -> Path:
    out = tmp_path_factory.mktemp("act-policy") / "run"
    _invoke(
        ["policy", "train", "--mode", MODE, "--data", str(tiny_dataset), "--encoder", str(tiny_encoder_run)]
        + ["--demonstrator", DEMONSTRATOR, "--preset", "tiny", "--out", str(out)]
        + ["--steps", str(POLICY_STEPS), "--threads", "1", "--quiet"]
    )
    return out


@dataclass(frozen=True)
class PromptVideo:
    frames: np.ndarray  # uint8 [T, 64, 64, 3]: an eval prompt of the demonstrator
    mp4: Path
    npz: Path
    tasks: list[str]


@pytest.fixture(scope="session")
def prompt_video(tiny_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> PromptVideo:
    from rhyme_data.dataset import KitchenDataset
    from rhyme_data.video import write_video

    episode = next(KitchenDataset(tiny_dataset).episodes("eval", DEMONSTRATOR))
    frames = episode["frames"]
    folder = tmp_path_factory.mktemp("prompt")
    mp4 = write_video(folder / "prompt.mp4", frames)
    npz = folder / "prompt.npz"
    np.savez(npz, frames=frames)
    return PromptVideo(frames, mp4, npz, list(episode.tasks))


@pytest.fixture(scope="session")
def tiny_manifest(
    tiny_dataset: Path,
    tiny_encoder_run: Path,
    tiny_policy_run: Path,
    tmp_path_factory: pytest.TempPathFactory,
) -> Path:
    """A ``manifest.json`` of the shape ``rhyme reproduce`` writes (store paths relative to it)."""
    folder = tmp_path_factory.mktemp("manifest")
    doc = {
        "data": str(tiny_dataset),
        "encoders": {DEMONSTRATOR: str(tiny_encoder_run)},
        "stores": {DEMONSTRATOR: "stores/" + DEMONSTRATOR},
        "policies": {DEMONSTRATOR: {MODE: str(tiny_policy_run)}},
    }
    (folder / "stores" / DEMONSTRATOR).mkdir(parents=True)
    path = folder / "manifest.json"
    path.write_text(json.dumps(doc, indent=2) + "\n")
    return path


class ActServer(ServerProcess):
    """``rhyme serve ARGS`` in a subprocess (uvicorn) on a free port; ready once /healthz answers."""

    def __init__(
        self,
        args: list[str],
        env: dict[str, str] | None = None,
        timeout: float = 120.0,
        port: int | None = None,
    ) -> None:
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        cmd = [sys.executable, "-c", "from rhyme_cli import app; app()", "serve"]
        cmd += ["--host", "127.0.0.1", "--port", str(self.port), "--log-level", "warning", *args]
        full_env = {**os.environ, "RHYME_THREADS": "2", "RHYME_TORCH_THREADS": "1", **(env or {})}
        self.proc = subprocess.Popen(
            cmd, cwd=REPO, env=full_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
        )
        self._wait_ready(timeout)


@pytest.fixture(scope="module")
def serve():
    """``serve(args, env=None, port=None)`` starts an ``ActServer``; all are stopped after the module."""
    started: list[ActServer] = []

    def start(args: list[str], env: dict[str, str] | None = None, port: int | None = None) -> ActServer:
        server = ActServer(args, env=env, port=port)
        started.append(server)
        return server

    yield start
    for server in started:
        server.stop()
