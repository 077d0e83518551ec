"""What the running service holds: settings, the store, metrics, the loaded models and /act state."""

from __future__ import annotations

from dataclasses import dataclass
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
    from server.thumbnails import Thumbnails


@dataclass
class ServiceState:
    """Everything a request handler reads; built once by the app's lifespan (``server/app.py``)."""

    settings: Settings
    store: ClipStore
    metrics: ServiceMetrics
    recall: RecallMonitor
    search: SearchConfig
    models: ModelPaths  # where the models came from (manifest, demonstrator, mode)
    sessions: SessionManager
    videos: RolloutVideos
    acts: Admission  # /act rollouts are CPU-bound: more at once than cores only slows each
    decodes: Admission
    searches: Admission
    thumbnails: Thumbnails  # frames of clips that arrived as videos (for the page)
    encoder: LoadedEncoder | None = None  # phi: enables video uploads
    policy: LoadedPolicy | None = None  # pi: enables /act


def get_state(request: Request) -> ServiceState:
    return request.app.state.rhyme
