"""The robot's camera frame of field 0 as PNG, with detections and the state written on it."""
from __future__ import annotations

import threading

from fastapi import APIRouter, Depends, Query, Response

from ... import views
from ..dependencies import get_services

router = APIRouter(prefix="/api", tags=["camera"])

_cache: dict = {}  # (version, annotated) -> PNG bytes of the latest snapshot
_lock = threading.Lock()


@router.get("/camera.png", response_class=Response, responses={200: {"content": {"image/png": {}}}})
async def camera_png(annotated: bool = Query(True, description="outline the detections, write the state"),
                     services=Depends(get_services)) -> Response:
    snap = services.worker.snapshot
    key = (snap.version, annotated)
    data = _cache.get(key)
    if data is None:
        image = views.camera_image(snap.robot_xy, snap.robot_theta, snap.ball_xy, services.params)
        if annotated:
            image = views.camera_view(snap, services.params, image=image)
        data = views.png(image)
        with _lock:
            _cache.clear()
            _cache[key] = data
    return Response(data, media_type="image/png", headers={"Cache-Control": "no-store", "X-Snapshot": str(snap.version)})
