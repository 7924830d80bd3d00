"""A live stream of the status as server-sent events (``event: status``)."""
from __future__ import annotations

import asyncio
import time

from fastapi import APIRouter, Query
from fastapi.responses import StreamingResponse
from starlette.background import BackgroundTask

from ..dependencies import ServicesDep
from ..schemas import content

router = APIRouter(prefix="/api", tags=["status"])
KEEPALIVE_S = 15.0


@router.get("/stream", response_class=StreamingResponse,
            responses={200: content("text/event-stream"),
                       429: {"description": "too many streams open (ServeSettings.max_streams)"}})
async def stream(services: ServicesDep, interval: float = Query(0.25, ge=0.02, le=10.0),
                 limit: int | None = Query(None, ge=1, description="stop after this many events")) -> StreamingResponse:
    """One ``status`` event whenever a new snapshot is out, at most one every ``interval``
    s, and a comment every 15 s to keep the connection open. A stream sleeps until the
    worker's next snapshot (no polling; a client that leaves is noticed by Starlette).
    Ends when the server stops, and after ``stream_max_s`` (10 min; the browser's
    EventSource reconnects). At most ``max_streams`` at once: one more is refused (429).
    Each event's ``data`` is the JSON of ``GET /api/status`` (the ``Status`` schema)."""
    worker = services.worker
    bell = services.bell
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
            last, sent, next_at = -1, 0, 0.0
            end = time.monotonic() + services.settings.stream_max_s
            yield b"retry: 2000\n\n"  # the browser reconnects 2 s after the stream ends
            while not services.stopping.is_set():
                now = time.monotonic()
                if now >= end:
                    return
                snap = worker.snapshot
                if snap.version == last:
                    if not await bell.wait(min(KEEPALIVE_S, end - now)) and time.monotonic() < end:
                        yield b": keep-alive\n\n"
                    continue
                if now < next_at:  # at most one event every interval s
                    await asyncio.sleep(min(next_at, end) - now)
                    continue
                last, next_at = snap.version, now + interval
                sent += 1
                yield snap.sse_frame
                if limit is not None and sent >= limit:
                    return
        finally:
            release()

    return StreamingResponse(events(), media_type="text/event-stream", background=BackgroundTask(release),
                             headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})
