"""Start a real ``rhyme serve`` for a benchmark and wait until ``/healthz`` answers."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def start_server(args: list[str], port: int, env: dict[str, str], timeout_s: float = 300) -> subprocess.Popen:
    import httpx

    cmd = [sys.executable, "-c", "from rhyme_cli import app; app()", "serve"]
    cmd += ["--host", "127.0.0.1", "--port", str(port), "--log-level", "warning", *args]
    proc = subprocess.Popen(cmd, cwd=REPO, env=env)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError("server exited")
        try:
            if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=2).status_code == 200:
                return proc
        except httpx.HTTPError:
            time.sleep(0.5)
    proc.kill()
    raise TimeoutError("server did not start")
