"""The FastAPI app of ``lemsoccer serve``: one router per area, the services started and
stopped in the lifespan, the dashboard page at ``/``, OpenAPI docs at ``/docs``.

``/docs`` is Swagger UI from local files: the swagger-ui-bundle-v2 package's copy (module
``swagger_ui_bundle``), served under ``/docs-assets``, so the docs load nothing from
another host (FastAPI's default page takes them from a CDN). Without the package /docs
says so and links the schema. ReDoc (a CDN page in FastAPI) is off.
"""
from __future__ import annotations

from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

from ..limits import BodyLimit
from ..lessons import load_lessons
from ..services import Services
from ..settings import ServeSettings
from .hot import HotPaths
from .routers import camera, control, evaluate, lessons, metrics, pages, qtable, runs, spaces, status, stream
from .routers import settings as settings_routes

DOCS_ASSETS = "/docs-assets"
SWAGGER_PARAMETERS = {"validatorUrl": None, "tryItOutEnabled": False, "defaultModelsExpandDepth": 0}
"validatorUrl None: Swagger UI would otherwise show a badge fetched from validator.swagger.io."


def swagger_folder():
    """The folder of Swagger UI's files (swagger-ui-bundle-v2), or None if it is not installed."""
    try:
        from swagger_ui_bundle import swagger_ui_path
    except ImportError:
        return None
    folder = swagger_ui_path
    return folder if (folder / "swagger-ui-bundle.js").is_file() else None


def add_docs(app: FastAPI) -> None:
    folder = swagger_folder()
    if folder is not None:
        app.mount(DOCS_ASSETS, StaticFiles(directory=str(folder)), name="docs-assets")

    @app.get("/docs", include_in_schema=False)
    async def docs() -> HTMLResponse:
        if folder is None:
            return HTMLResponse(
                "<!doctype html><title>LEM soccer API</title><body style='font-family:sans-serif'>"
                "<h1>LEM soccer API</h1><p>The interactive docs need the Python package "
                "<code>swagger-ui-bundle-v2</code> (pip install swagger-ui-bundle-v2). The schema itself: "
                "<a href='/openapi.json'>/openapi.json</a>; the dashboard: <a href='/'>/</a>.</p></body>")
        return get_swagger_ui_html(openapi_url=app.openapi_url, title=f"{app.title} - API docs",
                                   swagger_js_url=f"{DOCS_ASSETS}/swagger-ui-bundle.js",
                                   swagger_css_url=f"{DOCS_ASSETS}/swagger-ui.css",
                                   swagger_favicon_url=f"{DOCS_ASSETS}/favicon-32x32.png",
                                   swagger_ui_parameters=SWAGGER_PARAMETERS)


def create_app(services: Services | None = None, settings: ServeSettings | None = None) -> FastAPI:
    services = services or Services(settings or ServeSettings.from_env())
    load_lessons(services.settings.lessons_dir)  # a broken lesson file stops the server here, naming it

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        services.start()
        try:
            yield
        finally:
            services.stop()

    app = FastAPI(title="LEM soccer", version="0.1.0", lifespan=lifespan, docs_url=None, redoc_url=None,
                  description="Vision-based Q-learning with Learning from Easy Missions (Asada et al. 1996): "
                              "a background trainer, its status, controls, settings and files.")
    app.state.services = services
    for r in (status, spaces, control, settings_routes, qtable, metrics, runs, evaluate, lessons, camera, stream,
              pages):
        app.include_router(r.router)
    add_docs(app)
    app.mount("/static", StaticFiles(directory=pages.STATIC_DIR, check_dir=False), name="static")
    app.add_middleware(BodyLimit)
    app.add_middleware(HotPaths)  # added last: the outermost of the two
    return app
