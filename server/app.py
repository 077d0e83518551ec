"""The FastAPI application factory.

``create_app(settings)`` loads the models the settings name (an encoder for video
uploads, a policy for ``/act``; see ``server.loading``) and opens the store when the app
starts (lifespan), installs the error handlers, the body-size limit and the metrics
middleware, and includes one router per resource.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import numpy as np
from fastapi import FastAPI
from fastapi_offline import FastAPIOffline

from retrieval.errors import DimensionMismatch
from retrieval.faults import free_bytes
from retrieval.imagine import RecallMonitor
from retrieval.search import SearchConfig
from retrieval.store import ClipStore
from server import errors, openapi
from server.limits import Admission, BodyLimitMiddleware
from server.loading import load_models, resolve_models
from server.metrics import ServiceMetrics
from server.middleware import MetricsMiddleware
from server.rollout_videos import ACT_VIDEOS, RolloutVideos
from server.routes import act, clips, health, imagine, page
from server.sessions import SessionManager
from server.settings import Settings
from server.state import ServiceState
from server.thumbnails import THUMBNAILS, Thumbnails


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

    def act_inflight() -> float | None:
        return float(holder["state"].acts.inflight) if "state" in holder else None

    def sessions() -> float | None:
        state = holder.get("state")
        return float(len(state.sessions)) if state is not None and state.sessions is not None else None

    def store_writable() -> float | None:
        return float(not holder["state"].store.disk.full) if "state" in holder else None

    def store_free_bytes() -> float | None:
        if "state" not in holder:
            return None
        free = free_bytes(holder["state"].store.directory)
        return None if free is None else float(free)

    metrics = ServiceMetrics(clip_count, recall, act_inflight, sessions, store_writable, store_free_bytes)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # Models first: a bad path fails startup before anything is created on disk.
        paths = resolve_models(settings)
        if paths.encoder_run is not None and settings.torch_threads > 0:
            import torch

            torch.set_num_threads(settings.torch_threads)
        encoder, policy = load_models(paths, settings.policy_inference_steps)
        dim = settings.dim if settings.dim is not None else (encoder.dim if encoder else None)
        opened = store or ClipStore(
            settings.store_dir,
            dim=dim,
            frames_per_clip=settings.frames_per_clip,
            index_storage=settings.index_storage,
            index_on_disk=settings.index_on_disk,
            shards=settings.index_shards,
            backend=settings.index_backend,
        )
        if encoder is not None and opened.dim is not None and opened.dim != encoder.dim:
            if store is None:
                opened.close()
            raise DimensionMismatch(
                f"the store at {settings.store_dir} holds {opened.dim}-dim clips but the encoder "
                f"{paths.encoder_run} makes {encoder.dim}-dim embeddings"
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
            encoder=encoder,
            policy=policy,
            models=paths,
            sessions=SessionManager(
                settings.session_ttl_s, settings.max_sessions, settings.max_sessions_per_client
            ),
            videos=RolloutVideos(
                opened.directory / ACT_VIDEOS, settings.act_video_ttl_s, settings.max_act_videos
            ),
            acts=Admission("rollouts", settings.max_rollouts, settings.max_queued_rollouts, retry_after_s=2),
            decodes=Admission("video uploads", settings.max_decodes, settings.max_queued_decodes),
            searches=Admission("searches", settings.max_searches, settings.max_queued_searches),
            thumbnails=Thumbnails(opened.directory / THUMBNAILS),
        )
        holder["state"] = state
        app.state.rhyme = state
        warm_up_kernels()
        try:
            yield
        finally:
            state.videos.close()
            if store is None:
                opened.close()

    # FastAPIOffline serves Swagger UI and ReDoc from the installed package, not a CDN: /docs
    # works on a robot's network without internet access.
    app = FastAPIOffline(
        title="RHyME service",
        version="0.1.0",
        description="Play-clip store and Imagine-Demo (certified OT retrieval) for RHyME; with models "
        "loaded, video uploads and /act (robot actions for a demonstrator video). "
        "With RHYME_API_TOKEN set, writes, /imagine and /act need 'Authorization: Bearer <token>' "
        "(docs/SECURITY.md).",
        lifespan=lifespan,
    )
    errors.install(app)

    def obs_dim() -> int | None:
        policy = holder["state"].policy if "state" in holder else None
        return policy.obs_dim if policy is not None else None

    openapi.install(
        app, lambda: holder["state"].store.dim if "state" in holder else None, obs_dim, settings.max_act_steps
    )
    app.include_router(clips.router)
    app.include_router(imagine.router)
    app.include_router(act.router)
    app.include_router(health.router)
    app.include_router(page.router)
    app.add_middleware(
        BodyLimitMiddleware, max_body_bytes=settings.max_body_bytes, body_timeout_s=settings.body_timeout_s
    )
    app.add_middleware(MetricsMiddleware, metrics=metrics)
    return app


def app_from_env() -> FastAPI:
    """Factory for ``uvicorn --factory server.app:app_from_env`` (settings from ``RHYME_*``)."""
    return create_app(Settings.from_env())
