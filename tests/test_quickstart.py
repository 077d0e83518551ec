"""The README's quickstart runs as written: scripts/quickstart.sh is the README's block, line
for line, and it runs against `rhyme serve` on the tiny reproduction's manifest."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # a real server process (fast lane: -m 'not slow')
pytest_plugins = ["act_fixtures"]

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "scripts" / "quickstart.sh"
MARK = "# --- quickstart (README) ---\n"


def test_the_readme_block_is_the_script() -> None:
    readme = (REPO / "README.md").read_text()
    block = readme.split("### Quickstart", 1)[1].split("```bash\n", 1)[1].split("```", 1)[0]
    commands = SCRIPT.read_text().split(MARK, 1)[1]
    assert block.splitlines()[1:] == commands.splitlines()  # the first README line sets the defaults


def test_the_quickstart_runs_against_a_served_tiny_model(
    serve, tiny_reproduction: Path, tmp_path: Path
) -> None:
    server = serve(["--manifest", str(tiny_reproduction / "manifest.json"), "--demonstrator", "sphere-easy"])
    manifest = json.loads((tiny_reproduction / "manifest.json").read_text())
    bin_dir = Path(sys.executable).parent
    env = {
        **os.environ,
        "URL": server.url,
        "DATA": manifest["data"],
        "RHYME": str(bin_dir / "rhyme"),
        "PY": sys.executable,
        "MUJOCO_GL": "egl",
    }
    run = subprocess.run(
        ["bash", str(SCRIPT)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600
    )
    assert run.returncode == 0, run.stdout + run.stderr
    act = json.loads((tmp_path / "act.json").read_text())
    assert act["steps"] == 400 and len(act["actions"]) == 400
    assert (tmp_path / "rollout.mp4").stat().st_size > 1000
    assert len(json.loads((tmp_path / "imagine.json").read_text())["segments"]) == 4
    assert '"actions"' in run.stdout and "retrieved clips of" in run.stdout
    # Then the README's Python snippet, as written (its URL pointed at this server).
    readme = (REPO / "README.md").read_text()
    snippet = (
        "from client import RhymeClient" + readme.split("```python\nfrom client import RhymeClient", 1)[1]
    )
    snippet = snippet.split("```", 1)[0].replace("http://127.0.0.1:8000", server.url)
    run = subprocess.run(
        [sys.executable, "-c", snippet], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600
    )
    assert run.returncode == 0, run.stdout + run.stderr
    assert "(400, 9)" in run.stdout and (tmp_path / "rollout.mp4").stat().st_size > 1000
