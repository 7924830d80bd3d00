"""Status and configuration: what the dashboard polls and where the viser scene lives."""
from __future__ import annotations

from fastapi import APIRouter, Depends, Request, Response

from ..dependencies import get_serve_settings, get_services, get_worker
from ..security import require_token

router = APIRouter(prefix="/api", tags=["status"])


@router.get("/status", response_class=Response, responses={200: {"content": {"application/json": {}}}})
async def status(worker=Depends(get_worker)) -> Response:
    """Run state, counters, LEM stage, and field 0: state label, action, Q(s, .), poses
    (encoded once per snapshot)."""
    return Response(worker.snapshot.status_json, media_type="application/json")


@router.get("/config")
async def config(request: Request, services=Depends(get_services), settings=Depends(get_serve_settings)) -> dict:
    """Ports and URLs: ``viser_url`` is the 3-D scene for the dashboard's iframe (the page
    builds it from its own host name and ``viser_port``, which also works behind Docker)."""
    port = services.viser_port
    host = request.url.hostname or settings.host
    return {
        "viser_port": port,
        "viser_url": None if port is None else f"http://{host}:{port}/",
        "api_port": services.api_port,
        "snapshot_hz": settings.snapshot_hz,
        "watch_hz": settings.watch_hz,
        "token_required": settings.token is not None,
        "viser_controls": settings.show_viser_controls,
    }


@router.get("/auth", dependencies=[Depends(require_token)])
async def auth(settings=Depends(get_serve_settings)) -> dict:
    """200 if the request carries the server's token (or the server has none), else 401:
    the dashboard page checks a token with this before it unlocks its controls."""
    return {"ok": True, "token_required": settings.token is not None}
