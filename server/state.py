"""What the running service holds: settings, the store, metrics; later the encoder and policy."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from fastapi import Request

from retrieval.imagine import RecallMonitor
from retrieval.search import SearchConfig
from retrieval.store import ClipStore
from server.metrics import ServiceMetrics
from server.settings import Settings


@dataclass
class ServiceState:
    settings: Settings
    store: ClipStore
    metrics: ServiceMetrics
    recall: RecallMonitor
    search: SearchConfig
    encoder: Any = None  # attached by the video-upload work
    policy: Any = None  # attached by the /act work


def get_state(request: Request) -> ServiceState:
    return request.app.state.rhyme
