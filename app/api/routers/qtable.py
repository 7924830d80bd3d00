"""The Q-table as a file: download (.npz, .csv, .json) and upload (.npz, validated)."""
from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException, Request, Response

from core.qlearning import MAX_QTABLE_BYTES, load_qtable_bytes, qtable_csv, qtable_json, qtable_npz_bytes

from ..dependencies import get_worker, run_command

router = APIRouter(prefix="/api", tags=["qtable"])


def _meta(snap) -> dict:
    return {"settings": snap.settings, "steps": snap.steps, "updates": snap.updates, "stage": snap.learner["stage"]}


@router.get("/qtable.npz", response_class=Response,
            responses={200: {"content": {"application/octet-stream": {}}}})
async def qtable_npz(worker=Depends(get_worker)) -> Response:
    """q (319 x 9), labels, actions, version, meta: load with ``numpy.load(f)``."""
    snap = worker.snapshot
    return Response(qtable_npz_bytes(snap.q, meta=_meta(snap)), media_type="application/octet-stream",
                    headers={"Content-Disposition": 'attachment; filename="qtable.npz"'})


@router.get("/qtable.csv", response_class=Response, responses={200: {"content": {"text/csv": {}}}})
async def qtable_csv_file(worker=Depends(get_worker)) -> Response:
    return Response(qtable_csv(worker.snapshot.q), media_type="text/csv",
                    headers={"Content-Disposition": 'attachment; filename="qtable.csv"'})


@router.get("/qtable.json")
async def qtable_json_file(worker=Depends(get_worker)) -> dict:
    return qtable_json(worker.snapshot.q)


@router.put("/qtable", openapi_extra={"requestBody": {"content": {
    "application/octet-stream": {"schema": {"type": "string", "format": "binary"}},
    "multipart/form-data": {"schema": {"type": "object", "properties": {"file": {"type": "string",
                                                                                  "format": "binary"}}}}}}})
async def put_qtable(request: Request, worker=Depends(get_worker)) -> dict:
    """Upload a .npz Q-table (raw body, or a multipart field ``file``). It is validated
    (shape 319 x 9, finite, matching state labels); a bad file is refused with the
    reason (400, 413 if too large) and the table is left unchanged. A good one becomes
    the learner's table and the watch-mode policy ``uploaded``."""
    if request.headers.get("content-type", "").startswith("multipart/form-data"):
        form = await request.form()
        upload = form.get("file")
        if upload is None or isinstance(upload, str):
            raise HTTPException(status_code=400, detail="multipart upload needs a file field named 'file'")
        data = await upload.read(MAX_QTABLE_BYTES + 1)
    else:
        data = await request.body()
    if len(data) > MAX_QTABLE_BYTES:
        raise HTTPException(status_code=413, detail=f"file larger than {MAX_QTABLE_BYTES} bytes")
    try:
        q = load_qtable_bytes(data)
    except ValueError as exc:
        raise HTTPException(status_code=400, detail=f"not a valid Q-table: {exc}") from None
    snap = await run_command(worker, "qtable", q)
    return {"ok": True, "sum_max_q": float(q.max(axis=1).sum()), "status": snap.status}
