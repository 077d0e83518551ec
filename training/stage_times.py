"""Where a resumable pipeline's time goes, kept across its invocations.

``RUN/timings.json`` holds the seconds spent in each stage (summed over every invocation
that worked on it: a stage resumed after an interruption adds its remaining time; a stage
skipped because its output exists adds ~0) and each invocation's wall time, so
``wall_time_s`` is the whole run's time however many times it was resumed.

Written after every stage and, while a stage runs, every ``heartbeat_s`` seconds with that
stage's time so far under ``running``: an invocation killed mid-stage (SIGKILL, a lost
session) keeps its time to the last beat, and the next invocation adds it to the stage, so
a resumed run's total counts the interrupted stage's work on both sides of the kill.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from rhyme_common.atomic import write_text_atomic


def recorded_times(path: str | Path) -> tuple[dict[str, float], list[float]]:
    """``(seconds per stage, wall seconds per invocation)`` as ``path`` records them, a stage
    that an invocation died in included with its time to the last beat."""
    path = Path(path)
    doc = json.loads(path.read_text()) if path.is_file() else {}
    stages: dict[str, float] = dict(doc.get("stages", {}))
    if running := doc.get("running"):  # an invocation died in this stage: keep its time
        stages[running["stage"]] = round(stages.get(running["stage"], 0.0) + running["seconds"], 2)
    return stages, list(doc.get("invocations_s", []))


class StageTimes:
    def __init__(self, path: str | Path, heartbeat_s: float = 30.0) -> None:
        self.path = Path(path)
        self.heartbeat_s = heartbeat_s
        self.stages, self.invocations = recorded_times(self.path)
        self._started = time.perf_counter()
        self._running: tuple[str, float] | None = None
        self.invocations.append(0.0)  # this one, updated as it goes

    def _add(self, name: str, seconds: float) -> None:
        self.stages[name] = round(self.stages.get(name, 0.0) + seconds, 2)

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        started = time.perf_counter()
        self._running = (name, started)
        stop = threading.Event()
        beat = threading.Thread(target=self._beat, args=(stop,), name=f"timings {name}", daemon=True)
        beat.start()
        try:
            yield
        finally:
            stop.set()
            beat.join()
            self._running = None
            self._add(name, time.perf_counter() - started)
            self.save()

    def _beat(self, stop: threading.Event) -> None:
        while not stop.wait(self.heartbeat_s):
            self.save()

    @property
    def wall_time_s(self) -> float:
        """Every invocation's wall time, this one so far included."""
        return round(sum(self.invocations[:-1]) + time.perf_counter() - self._started, 2)

    def save(self) -> None:
        now = time.perf_counter()
        self.invocations[-1] = round(now - self._started, 2)
        doc: dict = {"stages": self.stages, "invocations_s": self.invocations}
        if self._running:
            name, started = self._running
            doc["running"] = {"stage": name, "seconds": round(now - started, 2)}
        write_text_atomic(self.path, json.dumps(doc, indent=2))
