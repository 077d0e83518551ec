"""The README's screenshot of the page: a served model acting on one of its dataset's prompts.

Starts ``rhyme serve`` on a manifest, opens ``/`` in headless Chromium (Debian's, through
Playwright, as ``tests/test_page.py`` does), runs ``/act`` on the first eval prompt of the
served demonstrator, waits for the rollout video, then ``/imagine`` on the first robot prompt,
and writes a PNG of the whole page::

    .venv/bin/python scripts/page_screenshot.py --manifest artifacts/demo/manifest.json \\
        --demonstrator sphere-easy --out docs/page.png
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def serve(manifest: Path, demonstrator: str, mode: str, port: int) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "rhyme_cli", "serve", "--manifest", str(manifest)]
    cmd += ["--demonstrator", demonstrator, "--mode", mode, "--port", str(port), "--log-level", "warning"]
    proc = subprocess.Popen(cmd, cwd=REPO, env={**os.environ, "MUJOCO_GL": "egl"})
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise SystemExit(f"rhyme serve exited with {proc.returncode}")
        try:
            if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=2).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        time.sleep(0.5)
    proc.terminate()
    raise SystemExit("rhyme serve did not become ready")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--manifest", type=Path, required=True)
    p.add_argument("--demonstrator", required=True)
    p.add_argument("--mode", default="rhyme-ot")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=REPO / "docs" / "page.png")
    args = p.parse_args()
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        raise SystemExit("no chromium (Debian: apt-get install chromium)")
    port = free_port()
    server = serve(args.manifest, args.demonstrator, args.mode, port)
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium, args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1500, "height": 900})
            page.goto(f"http://127.0.0.1:{port}/")
            page.wait_for_selector("#models >> text=policy:")
            page.wait_for_function("document.getElementById('act-prompt').options.length > 1")
            page.select_option("#act-prompt", f"{args.demonstrator}/0")
            page.fill("#act-seed", str(args.seed))
            page.click("#act-run")
            page.wait_for_selector("#completed-tasks", timeout=600_000)
            page.wait_for_function(
                "document.getElementById('act-rollout-video').readyState >= 2", timeout=120_000
            )
            page.select_option("#imagine-prompt", "robot/0")
            page.click("#imagine-run")
            page.wait_for_selector(".segment", timeout=120_000)
            page.wait_for_timeout(1500)  # the thumbnails and the videos' first frames
            args.out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(args.out), full_page=True)
            browser.close()
    finally:
        server.terminate()
        server.wait(timeout=30)
    print(args.out)


if __name__ == "__main__":
    main()
