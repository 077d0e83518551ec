"""Schemathesis against a real ``rhyme serve`` (uvicorn, loopback): every check, >= 1,000 requests.

The OpenAPI document must describe the service: no 5xx, no undocumented status, every
response body in its documented shape, invalid requests refused, valid ones accepted
(tests/schemathesis.toml says which refusals of schema-valid data are the service's own
rules), 405s with an Allow header.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from retrieval_fixtures import REPO, ServerProcess

pytestmark = pytest.mark.slow  # a real server process or the whole pipeline (fast lane: -m 'not slow')

pytest_plugins = ["act_fixtures"]
ST = shutil.which("st", path=str(Path(sys.executable).parent))


def _schemathesis(
    url: str, max_examples: int, token: str, config: str = "schemathesis.toml"
) -> tuple[int, str]:
    run = subprocess.run(
        [
            str(ST),
            "--config-file",
            str(REPO / "tests" / config),
            "run",
            f"{url}/openapi.json",
            "--checks",
            "all",
            "--max-examples",
            str(max_examples),
            "--seed",
            "1",
            "--header",
            f"Authorization: Bearer {token}",
            "--no-color",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=900,
    )
    return run.returncode, run.stdout + run.stderr


@pytest.mark.skipif(ST is None, reason="schemathesis is a dev dependency (pip install -e '.[dev]')")
def test_schemathesis_all_checks_pass_over_a_thousand_requests(tmp_path: Path) -> None:
    server = ServerProcess(tmp_path / "store", ("--dim", "16"), env={"RHYME_API_TOKEN": "fuzz"})
    try:
        code, report = _schemathesis(server.url, 48, "fuzz")
    finally:
        server.stop()
    generated = re.search(r"(\d+) generated", report)
    assert code == 0, report[-6000:]
    assert generated is not None and int(generated.group(1)) >= 1000, report[-2000:]


@pytest.mark.skipif(ST is None, reason="schemathesis is a dev dependency (pip install -e '.[dev]')")
def test_schemathesis_with_models_loaded(
    tmp_path: Path, tiny_encoder_run: Path, tiny_policy_run: Path
) -> None:
    """The video and /act routes past their "no model loaded" 409: forms, uploads, sessions."""
    args = ("--encoder", str(tiny_encoder_run), "--policy", str(tiny_policy_run))
    server = ServerProcess(tmp_path / "store", args, env={"RHYME_API_TOKEN": "fuzz"})
    try:
        code, report = _schemathesis(server.url, 10, "fuzz", "schemathesis-models.toml")
    finally:
        server.stop()
    assert code == 0, report[-6000:]
