"""The docs point at files that exist: the README's tables of folders and concepts, and no
reference to a file outside the repository."""

from __future__ import annotations

import os
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_every_file_the_readme_names_in_its_tables_exists() -> None:
    rows = [line for line in (REPO / "README.md").read_text().splitlines() if line.startswith("| ")]
    named = {m for row in rows for m in re.findall(r"`([\w./-]+\.(?:py|md|toml|sh))`", row)}
    assert len(named) > 15  # the concept map is there
    missing = sorted(p for p in named if not (REPO / p).exists() and not (REPO / "docs" / p).exists())
    assert not missing, missing


def _project_files(suffixes: tuple[str, ...]) -> list[Path]:
    skip = {".git", ".venv", "data", "runs", "artifacts", "stores", "build", "dist", "__pycache__"}
    out = []
    for root, dirs, files in os.walk(REPO):
        dirs[:] = [d for d in dirs if d not in skip and not d.startswith(".")]
        out += [Path(root) / f for f in files if f.endswith(suffixes)]
    return out


def test_no_source_or_doc_cites_a_file_outside_the_repository() -> None:
    outside = re.compile(r"\.\./shared|(?<![\w_])REFERENCE\.md")
    offenders = [
        str(path.relative_to(REPO))
        for path in _project_files((".py", ".md", ".sh", ".toml"))
        if path.name != "test_docs.py" and outside.search(path.read_text(errors="ignore"))
    ]
    assert not offenders, offenders
