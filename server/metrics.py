"""Small hand-written Prometheus metrics (counters, gauges, histograms) and their text exposition."""

from __future__ import annotations

import bisect
import threading
from collections.abc import Callable

LATENCY_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0)

LabelKey = tuple[tuple[str, str], ...]


def _labels(key: LabelKey, extra: tuple[tuple[str, str], ...] = ()) -> str:
    items = key + extra
    if not items:
        return ""
    body = ",".join(f'{k}="{_escape(v)}"' for k, v in items)
    return "{" + body + "}"


def _escape(value: str) -> str:
    return value.replace("\\", "\\\\").replace("\n", "\\n").replace('"', '\\"')


class Counter:
    def __init__(self, name: str, help_text: str) -> None:
        self.name, self.help, self.kind = name, help_text, "counter"
        self._values: dict[LabelKey, float] = {}
        self._lock = threading.Lock()

    def inc(self, amount: float = 1.0, **labels: str) -> None:
        key = tuple(sorted(labels.items()))
        with self._lock:
            self._values[key] = self._values.get(key, 0.0) + amount

    def value(self, **labels: str) -> float:
        return self._values.get(tuple(sorted(labels.items())), 0.0)

    def samples(self) -> list[str]:
        with self._lock:
            return [f"{self.name}{_labels(k)} {v:g}" for k, v in sorted(self._values.items())]


class Gauge:
    """A gauge read from a callback at scrape time (None = not exported)."""

    def __init__(self, name: str, help_text: str, read: Callable[[], float | None]) -> None:
        self.name, self.help, self.kind = name, help_text, "gauge"
        self._read = read

    def samples(self) -> list[str]:
        value = self._read()
        return [] if value is None else [f"{self.name} {value:g}"]


class Histogram:
    def __init__(self, name: str, help_text: str, buckets: tuple[float, ...] = LATENCY_BUCKETS) -> None:
        self.name, self.help, self.kind = name, help_text, "histogram"
        self.buckets = buckets
        self._series: dict[LabelKey, list[float]] = {}  # bucket counts..., sum, count
        self._lock = threading.Lock()

    def observe(self, value: float, **labels: str) -> None:
        key = tuple(sorted(labels.items()))
        with self._lock:
            series = self._series.setdefault(key, [0.0] * (len(self.buckets) + 2))
            slot = bisect.bisect_left(self.buckets, value)
            if slot < len(self.buckets):  # above the last bound only +Inf (the count) sees it
                series[slot] += 1
            series[-2] += value
            series[-1] += 1

    def samples(self) -> list[str]:
        out = []
        with self._lock:
            for key, series in sorted(self._series.items()):
                running = 0.0
                for bound, count in zip(self.buckets, series, strict=False):
                    running += count
                    out.append(f"{self.name}_bucket{_labels(key, (('le', f'{bound:g}'),))} {running:g}")
                out.append(f"{self.name}_bucket{_labels(key, (('le', '+Inf'),))} {series[-1]:g}")
                out.append(f"{self.name}_sum{_labels(key)} {series[-2]:g}")
                out.append(f"{self.name}_count{_labels(key)} {series[-1]:g}")
        return out


class Registry:
    def __init__(self) -> None:
        self._metrics: list[Counter | Gauge | Histogram] = []

    def add(self, metric: Counter | Gauge | Histogram) -> Counter | Gauge | Histogram:
        self._metrics.append(metric)
        return metric

    def render(self) -> str:
        lines = []
        for m in self._metrics:
            lines.append(f"# HELP {m.name} {m.help}")
            lines.append(f"# TYPE {m.name} {m.kind}")
            lines.extend(m.samples())
        return "\n".join(lines) + "\n"


class ServiceMetrics:
    """The service's metrics; gauges read live state through callbacks."""

    def __init__(
        self,
        clip_count: Callable[[], float | None],
        recall: Callable[[], float | None],
        act_inflight: Callable[[], float | None] = lambda: None,
        sessions: Callable[[], float | None] = lambda: None,
    ) -> None:
        self.registry = Registry()
        r = self.registry
        self.requests = r.add(
            Counter("rhyme_http_requests_total", "HTTP requests by method, route and status.")
        )
        self.latency = r.add(
            Histogram("rhyme_http_request_duration_seconds", "HTTP request latency by route.")
        )
        self.segments = r.add(
            Counter("rhyme_imagine_segments_total", "Query segments answered, by metric and mode.")
        )
        self.scored = r.add(
            Counter(
                "rhyme_imagine_candidates_scored_total", "Candidate clips scored exactly, by metric and mode."
            )
        )
        self.search_time = r.add(
            Histogram("rhyme_imagine_search_seconds", "Search time per /imagine request.")
        )
        self.unconverged = r.add(
            Counter("rhyme_imagine_unconverged_pairs_total", "Sinkhorn pairs that stopped at max_iter.")
        )
        self.clips_written = r.add(Counter("rhyme_clips_written_total", "Clips inserted (acknowledged)."))
        self.clips_deleted = r.add(Counter("rhyme_clips_deleted_total", "Clips deleted."))
        self.videos_decoded = r.add(Counter("rhyme_videos_decoded_total", "Uploaded videos decoded."))
        self.act_steps = r.add(Counter("rhyme_act_steps_total", "Policy action chunks, by route."))
        self.rollout_time = r.add(Histogram("rhyme_act_rollout_seconds", "Sim rollout time per /act."))
        self.stopped = r.add(
            Counter(
                "rhyme_work_stopped_total",
                "Requests whose client left: queued work skipped or running work stopped, by route and when.",
            )
        )
        self.step_time = r.add(Histogram("rhyme_act_session_step_seconds", "Policy time per session step."))
        r.add(Gauge("rhyme_clips", "Clips in the store.", clip_count))
        r.add(Gauge("rhyme_approx_recall", "Audited top-1 recall of approximate mode.", recall))
        r.add(Gauge("rhyme_act_inflight", "/act requests admitted (running or queued).", act_inflight))
        r.add(Gauge("rhyme_act_sessions", "Open closed-loop sessions.", sessions))
