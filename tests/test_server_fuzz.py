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

ST = shutil.which("st", path=str(Path(sys.executable).parent))


@pytest.mark.skipif(ST is None, reason="schemathesis is a dev dependency (pip install -e '.[dev]')")
def test_schemathesis_all_checks_pass_over_a_thousand_requests(tmp_path: Path) -> None:
    server = ServerProcess(tmp_path / "store", ("--dim", "16"), env={"RHYME_API_TOKEN": "fuzz"})
    try:
        run = subprocess.run(
            [
                str(ST),
                "--config-file",
                str(REPO / "tests" / "schemathesis.toml"),
                "run",
                f"{server.url}/openapi.json",
                "--checks",
                "all",
                "--max-examples",
                "40",
                "--seed",
                "1",
                "--header",
                "Authorization: Bearer fuzz",
                "--no-color",
            ],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=900,
        )
    finally:
        server.stop()
    report = run.stdout + run.stderr
    generated = re.search(r"(\d+) generated", report)
    assert run.returncode == 0, report[-6000:]
    assert generated is not None and int(generated.group(1)) >= 1000, report[-2000:]
