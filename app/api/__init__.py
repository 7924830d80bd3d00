"""The FastAPI app of ``lemsoccer serve``: one router per area, the services started and
stopped in the lifespan, the dashboard page at ``/``, OpenAPI docs at ``/docs``."""
from __future__ import annotations

from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from ..limits import BodyLimit
from ..services import Services
from ..settings import ServeSettings
from .hot import HotPaths
from .routers import camera, control, metrics, pages, qtable, status, stream
from .routers import settings as settings_routes


def create_app(services: Services | None = None, settings: ServeSettings | None = None) -> FastAPI:
    services = services or Services(settings or ServeSettings.from_env())

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        services.start()
        try:
            yield
        finally:
            services.stop()

    app = FastAPI(title="LEM soccer", version="0.1.0", lifespan=lifespan,
                  description="Vision-based Q-learning with Learning from Easy Missions (Asada et al. 1996): "
                              "a background trainer, its status, controls, settings and files.")
    app.state.services = services
    for r in (status, control, settings_routes, qtable, metrics, camera, stream, pages):
        app.include_router(r.router)
    app.mount("/static", StaticFiles(directory=pages.STATIC_DIR, check_dir=False), name="static")
    app.add_middleware(BodyLimit)
    app.add_middleware(HotPaths)  # added last: the outermost of the two
    return app
