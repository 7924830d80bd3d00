"""A live stream of the status as server-sent events (``event: status``)."""
from __future__ import annotations

import asyncio

from fastapi import APIRouter, Depends, Query, Request
from fastapi.responses import StreamingResponse

from ..dependencies import get_services

router = APIRouter(prefix="/api", tags=["status"])


@router.get("/stream", response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {}}}})
async def stream(request: Request, interval: float = Query(0.25, ge=0.02, le=10.0),
                 limit: int | None = Query(None, ge=1, description="stop after this many events"),
                 services=Depends(get_services)) -> StreamingResponse:
    """One ``status`` event whenever a new snapshot is out, checked every ``interval`` s,
    and a comment every 15 s to keep the connection open. Ends when the server stops."""
    worker = services.worker

    async def events():
        last, sent, quiet = -1, 0, 0.0
        while not services.stopping.is_set() and not await request.is_disconnected():
            snap = worker.snapshot
            if snap.version != last:
                last, quiet = snap.version, 0.0
                sent += 1
                yield f"id: {snap.version}\nevent: status\ndata: {snap.status_json.decode()}\n\n"
                if limit is not None and sent >= limit:
                    return
            elif quiet >= 15.0:
                quiet = 0.0
                yield ": keep-alive\n\n"
            await asyncio.sleep(interval)
            quiet += interval

    return StreamingResponse(events(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})
