"""Start a real ``rhyme serve`` for a benchmark and wait until ``/healthz`` answers."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    """A loopback port nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for_health(url: str, proc: subprocess.Popen, timeout_s: float, poll_s: float = 0.5) -> dict:
    """``/healthz``'s JSON once it answers 200; raises if ``proc`` exits first or time runs out."""
    import httpx

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"server exited with {proc.returncode} before /healthz answered")
        try:
            reply = httpx.get(f"{url}/healthz", timeout=2)
            if reply.status_code == 200:
                return reply.json()
        except httpx.HTTPError:
            pass
        time.sleep(poll_s)
    raise TimeoutError(f"no /healthz within {timeout_s:.0f} s")


def start_server(args: list[str], port: int, env: dict[str, str], timeout_s: float = 300) -> subprocess.Popen:
    cmd = [sys.executable, "-c", "from rhyme_cli import app; app()", "serve"]
    cmd += ["--host", "127.0.0.1", "--port", str(port), "--log-level", "warning", *args]
    proc = subprocess.Popen(cmd, cwd=REPO, env=env)
    try:
        wait_for_health(f"http://127.0.0.1:{port}", proc, timeout_s)
    except TimeoutError:
        proc.kill()
        raise
    return proc
