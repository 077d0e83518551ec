"""What the running service holds: settings, the store, metrics, the loaded models and /act state."""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from fastapi import Request

from retrieval.imagine import RecallMonitor
from retrieval.search import SearchConfig
from retrieval.store import ClipStore
from server.limits import Admission
from server.metrics import ServiceMetrics
from server.settings import Settings

if TYPE_CHECKING:
    from server.loading import LoadedEncoder, LoadedPolicy, ModelPaths
    from server.rollout_videos import RolloutVideos
    from server.sessions import SessionManager


@dataclass
class ServiceState:
    settings: Settings
    store: ClipStore
    metrics: ServiceMetrics
    recall: RecallMonitor
    search: SearchConfig
    encoder: LoadedEncoder | None = None  # phi: enables video uploads
    policy: LoadedPolicy | None = None  # pi: enables /act
    models: ModelPaths | None = None  # where they came from (manifest, demonstrator, mode)
    sessions: SessionManager | None = None
    videos: RolloutVideos | None = None
    # Rollouts are CPU-bound; more at once than cores only makes each one slower.
    rollouts: threading.Semaphore = field(default_factory=lambda: threading.Semaphore(1))
    act_inflight: int = 0  # /act requests admitted (running or waiting); only touched on the event loop
    decodes: Admission = field(default_factory=lambda: Admission("video uploads", 2, 4))
    searches: Admission = field(default_factory=lambda: Admission("searches", 2, 8))


def get_state(request: Request) -> ServiceState:
    return request.app.state.rhyme
