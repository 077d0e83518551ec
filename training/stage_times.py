"""Where a resumable pipeline's time goes, kept across its invocations.

``RUN/timings.json`` holds the seconds spent in each stage (summed over every invocation
that worked on it: a stage resumed after an interruption adds its remaining time; a stage
skipped because its output exists adds ~0) and each invocation's wall time, so
``wall_time_s`` is the whole run's time however many times it was resumed. Written after
every stage, so an interrupted invocation keeps what it measured.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from sim.atomic import write_text_atomic


class StageTimes:
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        doc = json.loads(self.path.read_text()) if self.path.is_file() else {}
        self.stages: dict[str, float] = dict(doc.get("stages", {}))
        self.invocations: list[float] = list(doc.get("invocations_s", []))
        self._started = time.perf_counter()
        self.invocations.append(0.0)  # this one, updated as it goes

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        started = time.perf_counter()
        try:
            yield
        finally:
            self.stages[name] = round(self.stages.get(name, 0.0) + time.perf_counter() - started, 2)
            self.save()

    @property
    def wall_time_s(self) -> float:
        """Every invocation's wall time, this one so far included."""
        return round(sum(self.invocations[:-1]) + time.perf_counter() - self._started, 2)

    def save(self) -> None:
        self.invocations[-1] = round(time.perf_counter() - self._started, 2)
        write_text_atomic(
            self.path, json.dumps({"stages": self.stages, "invocations_s": self.invocations}, indent=2)
        )
