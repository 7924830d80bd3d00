"""The robot's camera frame of field 0 as PNG, with detections and the state written on it."""
from __future__ import annotations

import threading

from fastapi import APIRouter, Query, Response

from ... import views
from ..dependencies import ServicesDep
from ..schemas import content

router = APIRouter(prefix="/api", tags=["camera"])

_cache: list = []  # [(snapshot, annotated, PNG bytes)] of the latest snapshot (by identity: one per app)
_lock = threading.Lock()


def camera_png(services, annotated: bool = True) -> tuple[bytes, int]:
    """(PNG, snapshot version) of field 0's camera, rendered once per snapshot and view."""
    snap = services.worker.snapshot
    for s, a, data in _cache:
        if s is snap and a == annotated:
            return data, snap.version
    image = views.camera_image(snap.robot_xy, snap.robot_theta, snap.ball_xy, services.params)
    if annotated:
        image = views.camera_view(snap, services.params, image=image)
    data = views.png(image)
    with _lock:
        _cache[:] = [e for e in _cache if e[0] is snap][:1] + [(snap, annotated, data)]
    return data, snap.version


def camera_headers(version: int) -> dict:
    return {"Cache-Control": "no-store", "X-Snapshot": str(version)}


@router.get("/camera.png", response_class=Response, responses={200: content("image/png", binary=True)})
async def camera(services: ServicesDep,
                 annotated: bool = Query(True, description="outline the detections, write the state")) -> Response:
    """Field 0 through the robot's camera as PNG: the detections outlined and the state
    written on it, or with ``annotated=false`` the plain 80 x 60 image."""
    data, version = camera_png(services, annotated)
    return Response(data, media_type="image/png", headers=camera_headers(version))
