"""What every benchmark that writes a results file shares: the command that wrote it, and the write."""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path


def command_line(script: str) -> str:
    """``python benchmarks/<script> <this invocation's arguments>``, shell-quoted: a results
    file's ``command`` (tests/test_results_files.py checks that a program here writes it)."""
    return " ".join(["python", f"benchmarks/{script}", *map(shlex.quote, sys.argv[1:])])


def emit(report: dict, out: Path | None) -> None:
    """Print ``report`` as indented JSON and, with ``out``, write the same text there."""
    text = json.dumps(report, indent=2)
    print(text)
    if out:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")
