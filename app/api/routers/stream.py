"""A live stream of the status as server-sent events (``event: status``)."""
from __future__ import annotations

import asyncio
import time

from fastapi import APIRouter, Depends, Query, Request
from fastapi.responses import StreamingResponse
from starlette.background import BackgroundTask

from ..dependencies import get_services

router = APIRouter(prefix="/api", tags=["status"])


@router.get("/stream", response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {}}},
                       429: {"description": "too many streams open (ServeSettings.max_streams)"}})
async def stream(request: Request, interval: float = Query(0.25, ge=0.02, le=10.0),
                 limit: int | None = Query(None, ge=1, description="stop after this many events"),
                 services=Depends(get_services)) -> StreamingResponse:
    """One ``status`` event whenever a new snapshot is out, checked every ``interval`` s,
    and a comment every 15 s to keep the connection open. Ends when the server stops, and
    after ``stream_max_s`` (10 min; the browser's EventSource reconnects). At most
    ``max_streams`` at once: one more is refused with 429."""
    worker = services.worker
    slots = services.streams
    slots.take()
    released = False

    def release() -> None:  # from the generator's end, or the response's background task, whichever is first
        nonlocal released
        if not released:
            released = True
            slots.give_back()

    async def events():
        try:
            last, sent, quiet = -1, 0, 0.0
            end = time.monotonic() + services.settings.stream_max_s
            yield "retry: 2000\n\n"
            while not services.stopping.is_set() and time.monotonic() < end and not await request.is_disconnected():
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
                await asyncio.sleep(max(0.0, min(interval, end - time.monotonic())))
                quiet += interval
        finally:
            release()

    return StreamingResponse(events(), media_type="text/event-stream", background=BackgroundTask(release),
                             headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})
