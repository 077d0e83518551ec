"""The service's Prometheus metrics, on ``prometheus_client``, in a registry of their own.

One registry per app (not the library's global one), so several apps in one process (the
tests) keep their counts apart. It also holds the library's process and platform
collectors (``process_cpu_seconds_total``, ``process_resident_memory_bytes``...). Gauges
of live state are read at scrape time and left out while they have no value (the
approximate recall before any audit, for one). Durations are in seconds.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

from prometheus_client import (
    CollectorRegistry,
    Counter,
    Histogram,
    PlatformCollector,
    ProcessCollector,
    disable_created_metrics,
    generate_latest,
)
from prometheus_client.core import GaugeMetricFamily
from prometheus_client.exposition import CONTENT_TYPE_PLAIN_0_0_4
from prometheus_client.registry import Collector

LATENCY_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0)
# generate_latest writes the classic text format (0.0.4), which every Prometheus version reads.
CONTENT_TYPE = CONTENT_TYPE_PLAIN_0_0_4

# The *_created series say when a counter was first made; for a service restarted with its
# store they mean nothing a dashboard needs, and they double the exposition.
disable_created_metrics()


class LiveGauges(Collector):
    """Gauges read from callbacks at scrape time; a callback returning None exports nothing."""

    def __init__(self, gauges: list[tuple[str, str, Callable[[], float | None]]]) -> None:
        self.gauges = gauges

    def collect(self) -> Iterator[GaugeMetricFamily]:
        for name, help_text, read in self.gauges:
            value = read()
            if value is not None:
                yield GaugeMetricFamily(name, help_text, value=float(value))

    def describe(self) -> list:
        return []  # names are checked at scrape time; describing would call the callbacks early


class ServiceMetrics:
    """The service's metrics; ``render()`` is the text exposition of ``GET /metrics``."""

    def __init__(
        self,
        clip_count: Callable[[], float | None],
        recall: Callable[[], float | None],
        act_inflight: Callable[[], float | None] = lambda: None,
        sessions: Callable[[], float | None] = lambda: None,
        store_writable: Callable[[], float | None] = lambda: None,
        store_free_bytes: Callable[[], float | None] = lambda: None,
    ) -> None:
        self.registry = r = CollectorRegistry()
        ProcessCollector(registry=r)
        PlatformCollector(registry=r)
        self.requests = Counter(
            "rhyme_http_requests",
            "HTTP requests by method, route and status.",
            ("method", "route", "status"),
            registry=r,
        )
        self.latency = Histogram(
            "rhyme_http_request_duration_seconds",
            "HTTP request latency by route.",
            ("route",),
            buckets=LATENCY_BUCKETS,
            registry=r,
        )
        self.segments = Counter(
            "rhyme_imagine_segments",
            "Query segments answered, by metric and mode.",
            ("metric", "mode"),
            registry=r,
        )
        self.scored = Counter(
            "rhyme_imagine_candidates_scored",
            "Candidate clips scored exactly, by metric and mode.",
            ("metric", "mode"),
            registry=r,
        )
        self.search_time = Histogram(
            "rhyme_imagine_search_seconds",
            "Search time per /imagine request, by metric and mode.",
            ("metric", "mode"),
            buckets=LATENCY_BUCKETS,
            registry=r,
        )
        self.unconverged = Counter(
            "rhyme_imagine_unconverged_pairs", "Sinkhorn pairs that stopped at max_iter.", registry=r
        )
        self.clips_written = Counter("rhyme_clips_written", "Clips inserted (acknowledged).", registry=r)
        self.clips_deleted = Counter("rhyme_clips_deleted", "Clips deleted.", registry=r)
        self.videos_decoded = Counter("rhyme_videos_decoded", "Uploaded videos decoded.", registry=r)
        self.act_steps = Counter("rhyme_act_steps", "Control steps simulated by /act rollouts.", registry=r)
        self.session_chunks = Counter(
            "rhyme_act_session_chunks", "Action chunks returned by /act/sessions steps.", registry=r
        )
        self.rollout_time = Histogram(
            "rhyme_act_rollout_seconds", "Sim rollout time per /act.", buckets=LATENCY_BUCKETS, registry=r
        )
        self.step_time = Histogram(
            "rhyme_act_session_step_seconds",
            "Policy time per session step.",
            buckets=LATENCY_BUCKETS,
            registry=r,
        )
        self.store_full = Counter(
            "rhyme_store_full_refusals", "Writes refused (507) because the store's disk is full.", registry=r
        )
        self.videos_unsaved = Counter(
            "rhyme_act_videos_unsaved", "Requested rollout videos not kept (their disk is full).", registry=r
        )
        self.stopped = Counter(
            "rhyme_work_stopped",
            "Requests whose client left: queued work skipped or running work stopped, by route and when.",
            ("route", "when"),
            registry=r,
        )
        r.register(
            LiveGauges(
                [
                    ("rhyme_clips", "Clips in the store.", clip_count),
                    ("rhyme_approx_recall", "Audited top-1 recall of approximate mode.", recall),
                    ("rhyme_act_inflight", "/act requests admitted (running or queued).", act_inflight),
                    ("rhyme_act_sessions", "Open closed-loop sessions.", sessions),
                    (
                        "rhyme_store_writable",
                        "1 while the store takes writes, 0 while its disk is full.",
                        store_writable,
                    ),
                    ("rhyme_store_free_bytes", "Bytes free on the store's filesystem.", store_free_bytes),
                ]
            )
        )

    def render(self) -> bytes:
        return generate_latest(self.registry)
