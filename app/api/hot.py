"""The two requests every open dashboard page repeats, ``GET /api/status`` and ``GET
/api/camera.png``, answered straight from the latest snapshot's encoded bytes, ahead of
FastAPI's routing, validation and dependency injection.

Why: the server and the trainer share one GIL, so every bit of Python a request runs is
time the training thread waits. Through FastAPI such a request costs about 0.85 ms of
it, here about 0.4 ms (uvicorn's own share); a class of 50 pages asks ~300 of them a
second. The answers are byte for byte the routes' (tests/test_fuzz_api.py compares
them); anything else (other query parameters, HEAD, tests that override dependencies)
goes on to the routes, which also stay for the OpenAPI docs.
"""
from __future__ import annotations

from urllib.parse import parse_qsl

from starlette.types import ASGIApp, Receive, Scope, Send

from .routers.camera import camera_headers, camera_png


async def _answer(send: Send, body: bytes, content_type: bytes, extra: dict | None = None) -> None:
    headers = [(b"content-length", str(len(body)).encode()), (b"content-type", content_type)]
    headers += [(k.lower().encode(), v.encode()) for k, v in (extra or {}).items()]
    await send({"type": "http.response.start", "status": 200, "headers": headers})
    await send({"type": "http.response.body", "body": body})


class HotPaths:
    def __init__(self, app: ASGIApp):
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and scope["method"] == "GET":
            path = scope["path"]
            if path in ("/api/status", "/api/camera.png"):
                fastapi_app = scope.get("app")
                if fastapi_app is not None and not fastapi_app.dependency_overrides:
                    services = fastapi_app.state.services
                    query = parse_qsl(scope["query_string"].decode("latin-1"), keep_blank_values=True)
                    if path == "/api/status" and not query:
                        await _answer(send, services.worker.snapshot.status_json, b"application/json")
                        return
                    if path == "/api/camera.png" and all(k == "v" for k, _ in query):  # ?v=: the page's cache buster
                        data, version = camera_png(services, True)
                        await _answer(send, data, b"image/png", camera_headers(version))
                        return
        await self.app(scope, receive, send)
