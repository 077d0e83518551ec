"""The house rules a new maintainer relies on: rooms of a readable size, one home per file format.

Walks the source files (not tests or benchmarks): none over ``MAX_LINES`` lines, and the
run directory's file name and the checkpoint reader each written in one module
(``training/runs.py``), so a change of layout is a change in one place.
"""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SOURCES = (
    "sim",
    "rhyme_data",
    "rhyme_common",
    "training",
    "retrieval",
    "server",
    "client",
    "docker",
    "scripts",
)
MAX_LINES = 400


def source_files() -> list[Path]:
    files = [p for folder in SOURCES for p in (REPO / folder).rglob("*.py")]
    files += [p for p in REPO.glob("*.py")]
    return sorted(p for p in files if ".venv" not in p.parts and "__pycache__" not in p.parts)


def modules_containing(text: str) -> list[str]:
    return [str(p.relative_to(REPO)) for p in source_files() if text in p.read_text()]


def test_no_source_file_is_over_the_line_limit():
    files = source_files()
    assert len(files) > 100  # the walk saw the project
    long = {str(p.relative_to(REPO)): n for p in files if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert long == {}


def test_checkpoints_are_read_and_run_configs_named_in_one_module():
    assert modules_containing("torch.load(") == ["training/runs.py"]
    assert modules_containing('"config.json"') == ["training/runs.py"]
