"""Status and configuration: what the dashboard polls and where the viser scene lives."""
from __future__ import annotations

from fastapi import APIRouter, Request, Response

from ...session import EXPERIMENT, LAYOUT, LIVE
from ..dependencies import TOKEN_REQUIRED, ServeSettingsDep, ServicesDep, WorkerDep
from ..schemas import Auth, Config, Status

router = APIRouter(prefix="/api", tags=["status"])


@router.get("/status", response_model=Status)
async def status(worker: WorkerDep) -> Response:
    """Run state, counters, LEM stage, and field 0: state label, action, Q(s, .), poses
    (encoded once per snapshot, sent as it is)."""
    return Response(worker.snapshot.status_json, media_type="application/json")


@router.get("/config", response_model=Config)
async def config(request: Request, services: ServicesDep, settings: ServeSettingsDep) -> dict:
    """Ports and URLs: ``viser_url`` is the 3-D scene for the dashboard's iframe (the page
    builds it from its own host name and ``viser_port``, which also works behind Docker)."""
    port = services.viser_port
    host = request.url.hostname or settings.host
    return {
        "viser_port": port,
        "viser_url": None if port is None else f"http://{host}:{port}/",
        "api_port": services.api_port,
        "snapshot_hz": settings.snapshot_hz,
        "watch_hz": services.worker.watch_hz,
        "token_required": settings.token is not None,
        "viser_controls": settings.show_viser_controls,
        "experiment_settings": list(EXPERIMENT),
        "layout_settings": list(LAYOUT),
        "live_settings": list(LIVE),
        "run_dir": settings.run_dir,
        "autostart": settings.autostart,
    }


@router.get("/auth", response_model=Auth, dependencies=[TOKEN_REQUIRED])
async def auth(settings: ServeSettingsDep) -> dict:
    """200 if the request carries the server's token (or the server has none), else 401:
    the dashboard page checks a token with this before it unlocks its controls."""
    return {"ok": True, "token_required": settings.token is not None}
