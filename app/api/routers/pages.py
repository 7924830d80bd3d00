"""The dashboard page and its assets (static/: every asset local, no CDN)."""
from __future__ import annotations

import os
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse, HTMLResponse

from ..schemas import content

APP_DIR = Path(__file__).resolve().parents[2]


def static_dir() -> Path:
    """The dashboard's files: LEMSOCCER_STATIC_DIR if set; else app/static/ in an installed wheel
    (pyproject.toml maps the repo's static/ to the package app.static), else the repo's top-level
    static/ beside app/ (a checkout, or an editable install)."""
    if os.environ.get("LEMSOCCER_STATIC_DIR"):
        return Path(os.environ["LEMSOCCER_STATIC_DIR"])
    installed = APP_DIR / "static"
    return installed if (installed / "index.html").is_file() else APP_DIR.parent / "static"


STATIC_DIR = static_dir()

router = APIRouter(tags=["dashboard"])


@router.get("/", response_class=HTMLResponse, responses={200: content("text/html")})
async def index() -> FileResponse:
    """The dashboard page (static/index.html)."""
    return FileResponse(STATIC_DIR / "index.html", headers={"Cache-Control": "no-cache"})
