"""Labels files for folders of videos: one row per file with its tasks (and split).

* CSV with a header ``file,tasks[,split]`` (or ``file,task``): tasks separated by ``;`` in
  task order;
* JSON: a list of ``{"file", "tasks" or "task" (one task or a list), "split", "segments"}``
  objects, or an object ``{file: tasks}``.

Read by ``rhyme data import-videos`` (into a dataset) and ``rhyme-client add-clips
--videos`` (into a running service). Pure Python: no MuJoCo, no torch.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path


class LabelsError(ValueError):
    """A labels file that cannot be read as CSV or JSON rows of file and tasks."""


@dataclass
class LabelRow:
    file: str
    tasks: list[str]
    split: str = "play"
    segments: list[list] | None = None


TASK_KEYS = ("tasks", "task")  # one task per video is the common case


def task_key(names: object) -> str | None:
    """Which of ``TASK_KEYS`` a row's keys (or a CSV header) hold, if any."""
    return next((k for k in TASK_KEYS if k in names), None)  # type: ignore[operator]


def read_labels(path: str | Path) -> list[LabelRow]:
    """Rows of a CSV (``file,tasks[,split]``, tasks ``;``-separated) or JSON labels file."""
    path = Path(path)
    text = path.read_text()
    if path.suffix.lower() == ".json":
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise LabelsError(f"{path}: not valid JSON ({exc})") from None
        items = [{"file": k, "tasks": v} for k, v in doc.items()] if isinstance(doc, dict) else doc
        if not isinstance(items, list):
            raise LabelsError(f"{path}: expected a list of rows or an object of file -> tasks")
        rows = []
        for i, item in enumerate(items):
            key = task_key(item) if isinstance(item, dict) else None
            if key is None or "file" not in item:
                found = sorted(item) if isinstance(item, dict) else type(item).__name__
                raise LabelsError(f"{path}: row {i} needs 'file' and 'tasks' (or 'task'); it has {found}")
            tasks = [item[key]] if isinstance(item[key], str) else list(item[key])
            rows.append(
                LabelRow(str(item["file"]), tasks, str(item.get("split", "play")), item.get("segments"))
            )
        return rows
    reader = csv.DictReader(text.splitlines())
    header = [name.strip() for name in reader.fieldnames or ()]
    reader.fieldnames = header
    key = task_key(header)
    if key is None or "file" not in header:
        raise LabelsError(
            f"{path}: a CSV labels file needs a header with 'file' and 'tasks' (or 'task'), and "
            f"optionally 'split'; its header has {header}"
        )
    return [
        LabelRow(
            row["file"].strip(),
            [t.strip() for t in (row[key] or "").split(";") if t.strip()],
            (row.get("split") or "play").strip(),
        )
        for row in reader
    ]
