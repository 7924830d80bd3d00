"""Bounds on what one client can make the server hold: the size of a request body (every
route: uvicorn itself reads any length) and the number of open event streams."""
from __future__ import annotations

import asyncio
import threading

from fastapi import HTTPException
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

MAX_BODY_BYTES = 2_000_000
"chosen: the largest upload (a 1 MB Q-table, multipart) with room to spare."


class BodyLimit:
    """413 for a request body over ``limit`` bytes: at once if its Content-Length says so,
    else as soon as the bytes received pass it (a chunked body)."""

    def __init__(self, app: ASGIApp, limit: int = MAX_BODY_BYTES):
        self.app, self.limit = app, limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length = dict(scope["headers"]).get(b"content-length")
        if length is not None and (not length.isdigit() or int(length) > self.limit):
            code, why = (413, f"request body larger than {self.limit} bytes") if length.isdigit() else (
                400, "Content-Length is not a number")
            await JSONResponse({"detail": why}, status_code=code)(scope, receive, send)
            return
        received = 0

        async def limited() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.limit:  # raised inside the handler that reads: FastAPI answers 413
                    raise HTTPException(status_code=413, detail=f"request body larger than {self.limit} bytes")
            return message

        await self.app(scope, limited, send)


class StreamSlots:
    """At most ``limit`` event streams at once; one more is refused (429) instead of
    queueing without end."""

    def __init__(self, limit: int):
        self.limit = limit
        self.open = 0
        self._lock = threading.Lock()

    def take(self) -> None:
        with self._lock:
            if self.open >= self.limit:
                raise HTTPException(status_code=429, headers={"Retry-After": "5"},
                                    detail=f"{self.limit} event streams are open already; try again later")
            self.open += 1

    def give_back(self) -> None:
        with self._lock:
            self.open -= 1


class SnapshotBell:
    """Wakes the event streams when the worker publishes a snapshot, so that an open
    stream costs nothing between snapshots (instead of each one polling). ``ring`` is
    called from the worker thread; ``wait`` runs on the server's event loop. All the
    streams waiting for one snapshot share one future (no task per stream and snapshot)."""

    def __init__(self):
        self.listeners = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._future: asyncio.Future | None = None

    def ring(self, _snapshot=None) -> None:
        loop = self._loop
        if loop is not None and self.listeners:
            try:
                loop.call_soon_threadsafe(self._set)
            except RuntimeError:  # that loop has closed (a test client's); the next wait attaches anew
                pass

    def _set(self) -> None:
        future, self._future = self._future, None
        if future is not None and not future.done():
            future.set_result(True)

    async def wait(self, timeout: float) -> bool:
        """True when rung, False after ``timeout`` seconds."""
        loop = asyncio.get_running_loop()
        if loop is not self._loop:
            self._loop, self._future = loop, None
        if self._future is None:
            self._future = loop.create_future()
        self.listeners += 1
        try:
            done, _ = await asyncio.wait((self._future,), timeout=timeout)
            return bool(done)
        finally:
            self.listeners -= 1
