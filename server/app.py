"""The FastAPI application factory.

``create_app(settings)`` opens the store when the app starts (lifespan), installs
the error handlers, the body-size limit and the metrics middleware, and includes
one router per resource. Later work adds routers (``/act``, video uploads) with
``app.include_router`` and attaches loaded models to ``app.state.rhyme``.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import numpy as np
from fastapi import FastAPI

from retrieval.imagine import RecallMonitor
from retrieval.search import SearchConfig
from retrieval.store import ClipStore
from server import errors
from server.limits import BodyLimitMiddleware
from server.metrics import ServiceMetrics
from server.middleware import MetricsMiddleware
from server.routes import clips, health, imagine
from server.settings import Settings
from server.state import ServiceState


def warm_up_kernels() -> None:
    """Compile (or load from cache) the numba kernels before the first request."""
    from retrieval.distances.ot import sinkhorn_distances
    from retrieval.distances.tcc import tcc_distances

    x = np.eye(4, 8, dtype=np.float32)
    sinkhorn_distances(x, x[None])
    tcc_distances(x, x[None])


def create_app(settings: Settings | None = None, store: ClipStore | None = None) -> FastAPI:
    settings = settings or Settings.from_env()
    holder: dict[str, ServiceState] = {}

    def clip_count() -> float | None:
        return float(len(holder["state"].store)) if "state" in holder else None

    def recall() -> float | None:
        return holder["state"].recall.recall if "state" in holder else None

    metrics = ServiceMetrics(clip_count, recall)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        opened = store or ClipStore(
            settings.store_dir, dim=settings.dim, frames_per_clip=settings.frames_per_clip
        )
        search = SearchConfig(
            reg=settings.reg, tol=settings.tol, approx_candidates=settings.approx_candidates
        )
        state = ServiceState(
            settings=settings,
            store=opened,
            metrics=metrics,
            recall=RecallMonitor(settings.audit_rate),
            search=search.validated(),
        )
        holder["state"] = state
        app.state.rhyme = state
        warm_up_kernels()
        try:
            yield
        finally:
            if store is None:
                opened.close()

    app = FastAPI(
        title="RHyME retrieval service",
        version="0.1.0",
        description="Play-clip store and Imagine-Demo (certified OT retrieval) for RHyME. "
        "Writes need 'Authorization: Bearer <token>' when RHYME_API_TOKEN is set; reads and /imagine do not.",
        lifespan=lifespan,
    )
    errors.install(app)
    app.include_router(clips.router)
    app.include_router(imagine.router)
    app.include_router(health.router)
    app.add_middleware(BodyLimitMiddleware, max_body_bytes=settings.max_body_bytes)
    app.add_middleware(MetricsMiddleware, metrics=metrics)
    return app


def app_from_env() -> FastAPI:
    """Factory for ``uvicorn --factory server.app:app_from_env`` (settings from ``RHYME_*``)."""
    return create_app(Settings.from_env())
