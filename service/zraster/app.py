"""The HTTP service: POST /render, POST /convert, GET /healthz, GET /version.

Built by ``create_app`` (uvicorn: ``zraster.app:create_app --factory``) from the routers of
zraster.api. Bodies are read by async dependencies within their size and time limits; the
work (reading, rendering, converting) waits for a render slot without holding a thread and
runs on threads of its own under the time budget, and the core releases the GIL, so
concurrent renders use every core while the event loop, /healthz and /version stay free.
"""

from __future__ import annotations

import time
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from . import __version__, schema
from .api import convert, render, static
from .api.deps import BodyMemory, Work
from .api.errors import install_handlers
from .api.memory import reuse_freed_memory, startup_heap_frozen
from .api.settings import Settings

__all__ = ["Settings", "create_app"]


def _openapi(app: FastAPI) -> dict:
    if app.openapi_schema is None:
        doc = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
        doc.setdefault("components", {}).setdefault("schemas", {}).update(schema.components())
        app.openapi_schema = doc
    return app.openapi_schema


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings.from_env()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        app.state.started = time.time()
        reuse_freed_memory()
        with startup_heap_frozen():
            app.state.work = Work(settings)  # after start-up: what is resident now is idle
            try:
                yield
            finally:
                app.state.work.close()
                app.state.work = Work(settings)  # for a next start, or a client without the lifespan

    app = FastAPI(title="zraster", version=__version__, lifespan=lifespan,
                  description="Render a JSON scene to an image with the lecture's z-buffer pipeline; "
                              "convert colors between models.")
    app.state.settings = settings
    app.state.bodies = BodyMemory(settings.max_bodies_bytes)
    app.state.work = Work(settings)  # replaced at start-up; a client that skips the lifespan uses this one
    app.openapi = lambda: _openapi(app)
    install_handlers(app)
    for router in (render.router, convert.router, static.router):
        app.include_router(router)
    return app
