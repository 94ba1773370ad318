"""The FastAPI application: ``create_app(settings)``; ``uvicorn --factory service.app:create_app``.

The lifespan opens the job store (recovering jobs a previous run left unfinished) and starts
the worker processes, which load the models; it stops them on shutdown.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import IO

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.staticfiles import StaticFiles

from service.errors import install_error_handlers
from service.jobs import JobService
from service.routes import docs, health, plausibility, reconstructions, viewer
from service.routes.viewer import STATIC_DIR
from service.settings import Settings, get_settings
from service.uploads import BodySizeLimit

log = logging.getLogger(__name__)

DESCRIPTION = """One photo of a person in a room in; a 3D scene out (body mesh, object boxes and
meshes, floor, room layout, camera pitch and roll), with a physics-engine plausibility report.

Jobs run in worker processes: `POST /v1/reconstructions` answers 202 with a `Location`; poll it
until `status` is `done` or `failed`. Errors always have the body
`{"error": {"code", "message", "field"}}`.
"""


def create_app(settings: Settings | None = None, data_dir_lock: IO[str] | None = None) -> FastAPI:
    """Build the app. Without ``settings`` they come from the environment (``get_settings``);
    ``data_dir_lock``: the data folder's lock if the caller holds it (``service.jobs.lock_data_dir``)."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        service = JobService(settings, data_dir_lock)
        service.start()
        app.state.jobs = service
        log.info("holoscene service: %d workers, data in %s", settings.workers, settings.data_dir)
        try:
            yield
        finally:
            service.stop()

    from holoscene import __version__

    # FastAPI's own /docs and /redoc load Swagger UI / ReDoc from a CDN, and this service makes
    # no third-party requests: /docs is served from our own copy (service.routes.docs).
    app = FastAPI(title="holoscene", version=__version__, description=DESCRIPTION,
                  lifespan=lifespan, docs_url=None, redoc_url=None)
    app.state.settings = settings
    install_error_handlers(app)
    app.include_router(reconstructions.router)
    app.include_router(viewer.router)
    app.include_router(plausibility.router)
    app.include_router(health.router)
    app.include_router(docs.router)
    app.mount("/static/vendor", StaticFiles(directory=settings.vendor_dir, check_dir=False),
              name="vendor")
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins,
                           allow_methods=["GET", "POST", "DELETE"],
                           allow_headers=["X-API-Key", "Content-Type"],
                           expose_headers=["Location", "Retry-After"])
    app.add_middleware(BodySizeLimit, limit=settings.max_upload_bytes)
    return app
