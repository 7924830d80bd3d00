"""The Q-table as a file: download (.npz, .csv, .json) and upload (any of the three, validated:
app/uploads.py)."""
from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request, Response

from core.files.qtable import (
    MAX_QTABLE_BYTES,
    qtable_csv,
    qtable_json,
    qtable_npz_bytes,
)

from ...uploads import parse_qtable, sniff
from ..dependencies import TOKEN_REQUIRED, WorkerDep, run_command
from ..schemas import QTableJSON, Uploaded, content

router = APIRouter(prefix="/api", tags=["qtable"])


def _meta(snap) -> dict:
    return {"settings": snap.settings, "steps": snap.steps, "updates": snap.updates, "stage": snap.learner["stage"]}


@router.get("/qtable.npz", response_class=Response, responses={200: content("application/octet-stream", binary=True)})
async def qtable_npz(worker: WorkerDep) -> Response:
    """q (319 x 9), labels, actions, version, meta: load with ``numpy.load(f)``."""
    snap = worker.snapshot
    return Response(qtable_npz_bytes(snap.q, meta=_meta(snap)), media_type="application/octet-stream",
                    headers={"Content-Disposition": 'attachment; filename="qtable.npz"'})


@router.get("/qtable.csv", response_class=Response, responses={200: content("text/csv")})
async def qtable_csv_file(worker: WorkerDep) -> Response:
    """One row per state: state, label, then Q(s, a) of the 9 actions (FF, FS ... BB)."""
    return Response(qtable_csv(worker.snapshot.q), media_type="text/csv",
                    headers={"Content-Disposition": 'attachment; filename="qtable.csv"'})


@router.get("/qtable.json", response_model=QTableJSON)
async def qtable_json_file(worker: WorkerDep) -> dict:
    return qtable_json(worker.snapshot.q)


UPLOAD_TYPES = {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}},
                "text/csv": {"schema": {"type": "string"}},
                "application/json": {"schema": {"type": "object"}},
                "multipart/form-data": {"schema": {"type": "object",
                                                   "properties": {"file": {"type": "string", "format": "binary"}}}}}
MULTIPART_SLACK = 64 * 1024  # room for a multipart body's boundaries and part headers


async def read_body(request: Request, limit: int) -> bytes:
    """The request body, refused with 413 as soon as it passes ``limit`` bytes (the
    Content-Length, if sent, is checked before anything is read)."""
    length = request.headers.get("content-length")
    if length is not None:
        if not length.isdigit():
            raise HTTPException(status_code=400, detail="Content-Length is not a number")
        if int(length) > limit:
            raise HTTPException(status_code=413, detail=f"file larger than {MAX_QTABLE_BYTES} bytes")
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise HTTPException(status_code=413, detail=f"file larger than {MAX_QTABLE_BYTES} bytes")
        chunks.append(chunk)
    return b"".join(chunks)


async def uploaded_bytes(request: Request) -> bytes:
    """The file of ``PUT /api/qtable``: the raw body, or the multipart field ``file``."""
    if not request.headers.get("content-type", "").lower().startswith("multipart/form-data"):
        return await read_body(request, MAX_QTABLE_BYTES)
    request._body = await read_body(request, MAX_QTABLE_BYTES + MULTIPART_SLACK)  # form() parses it from here
    try:
        form = await request.form(max_files=1, max_fields=8, max_part_size=MAX_QTABLE_BYTES)
    except HTTPException:
        raise
    except Exception as exc:  # python-multipart on a malformed body (no boundary, cut short ...)
        raise HTTPException(status_code=400, detail=f"malformed multipart body: {type(exc).__name__}") from None
    upload = form.get("file")
    if upload is None or isinstance(upload, str):
        raise HTTPException(status_code=400, detail="multipart upload needs a file field named 'file'")
    return await upload.read(MAX_QTABLE_BYTES + 1)


@router.put("/qtable", response_model=Uploaded, dependencies=[TOKEN_REQUIRED],
            openapi_extra={"requestBody": {"content": UPLOAD_TYPES}},
            responses={400: {"description": "not a valid Q-table (the reason in detail)"},
                       413: {"description": "file too large"}})
async def put_qtable(request: Request, worker: WorkerDep) -> dict:
    """Upload a Q-table: .npz, .csv or .json, as the downloads give them (raw body, or a
    multipart field ``file``; the format is read from the file itself). It is validated
    (shape 319 x 9, finite numbers, matching state labels, version, no pickles); a bad file
    is refused with the reason (400, 413 if over 1 MB) and the table is left unchanged.
    A good one becomes the learner's table and the watch-mode policy ``uploaded``."""
    data = await uploaded_bytes(request)
    if len(data) > MAX_QTABLE_BYTES:
        raise HTTPException(status_code=413, detail=f"file larger than {MAX_QTABLE_BYTES} bytes")
    try:
        kind = sniff(data)
        q = parse_qtable(data)
    except ValueError as exc:
        raise HTTPException(status_code=400, detail=f"not a valid Q-table: {exc}") from None
    snap = await run_command(worker, "qtable", q)
    return {"ok": True, "format": kind, "sum_max_q": float(q.max(axis=1).sum()), "status": snap.status}
