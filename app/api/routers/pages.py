"""The dashboard page and its assets (static/: every asset local, no CDN)."""
from __future__ import annotations

import os
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse, HTMLResponse

from ..schemas import content

STATIC_DIR = Path(os.environ.get("LEMSOCCER_STATIC_DIR", Path(__file__).resolve().parents[3] / "static"))

router = APIRouter(tags=["dashboard"])


@router.get("/", response_class=HTMLResponse, responses={200: content("text/html")})
async def index() -> FileResponse:
    """The dashboard page (static/index.html)."""
    return FileResponse(STATIC_DIR / "index.html", headers={"Cache-Control": "no-cache"})
