"""Shared helpers for the retrieval and server tests: small synthetic data and a real server process."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np

from retrieval.synthetic import make_clips, make_episodes, make_world

REPO = Path(__file__).resolve().parents[1]


def unit_rows(rng: np.random.Generator, *shape: int) -> np.ndarray:
    x = rng.standard_normal(shape)
    return (x / np.linalg.norm(x, axis=-1, keepdims=True)).astype(np.float32)


def small_world(dim: int = 32, n_tasks: int = 6, seed: int = 0):
    return make_world(n_tasks=n_tasks, dim=dim, seed=seed)


def small_clips(n: int = 200, dim: int = 32, frames: int = 30, seed: int = 1, n_tasks: int = 6):
    world = small_world(dim=dim, n_tasks=n_tasks)
    clips, tasks = make_clips(world, n, n_frames=frames, seed=seed)
    return world, clips, tasks


def small_episodes(world, n: int = 3, seed: int = 3, frames_per_task: int = 40):
    return make_episodes(world, n, tasks_per_episode=4, frames_per_task=frames_per_task, seed=seed)[0]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServerProcess:
    """``rhyme serve`` in a subprocess on a free loopback port; waits for /healthz."""

    def __init__(
        self, store: Path, extra_args: tuple[str, ...] = (), env: dict[str, str] | None = None
    ) -> None:
        self.store = store
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        cmd = [
            sys.executable,
            "-c",
            "from rhyme_cli import app; app()",
            "serve",
            "--store",
            str(store),
            "--host",
            "127.0.0.1",
            "--port",
            str(self.port),
            "--log-level",
            "warning",
            *extra_args,
        ]
        full_env = {**os.environ, "RHYME_THREADS": "2", **(env or {})}
        self.proc = subprocess.Popen(
            cmd, cwd=REPO, env=full_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
        )
        self._wait_ready()

    def _wait_ready(self, timeout: float = 90.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                out = self.proc.stdout.read().decode() if self.proc.stdout else ""
                raise RuntimeError(f"server exited with {self.proc.returncode}:\n{out}")
            try:
                if httpx.get(self.url + "/healthz", timeout=1.0).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        self.stop()
        raise TimeoutError("server did not become ready")

    def kill_hard(self) -> None:
        """SIGKILL: no shutdown hooks, no flushing: what a crash looks like."""
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=10)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        if self.proc.stdout:
            self.proc.stdout.close()
