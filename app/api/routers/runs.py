"""Saved runs: the runs that a reset, a new experiment or a Q-table upload replaced, kept
whole in ``<run-dir>/runs/<id>/`` (app/checkpoints.py, ``RunArchive``), listed and downloadable."""
from __future__ import annotations

import csv
import io
import json

from fastapi import APIRouter, HTTPException, Path, Query, Response

from ...checkpoints import RUN_FILES, RUN_ID
from ...snapshot import finite
from ..dependencies import ServicesDep
from ..schemas import Metrics, RunInfo, Runs, content
from .metrics import metrics_json

router = APIRouter(prefix="/api/runs", tags=["runs"])
RunId = Path(pattern=RUN_ID, description="a saved run's id, as GET /api/runs lists it")


@router.get("", response_model=Runs)
def runs(services: ServicesDep) -> dict:
    """Every saved run, oldest first: its id, when and why it was saved, its settings in
    a few words (``label``) and in full, its counters and LEM shifts, and its files."""
    return {"runs": services.runs.list(), "folder": services.runs.folder}


def _file(services, rid: str, name: str) -> bytes:
    try:
        return services.runs.read(rid, name)
    except KeyError:
        raise HTTPException(status_code=404, detail=f"no saved run {rid!r} with {name}") from None


def _download(services, rid: str, name: str) -> Response:
    return Response(_file(services, rid, name), media_type=RUN_FILES[name],
                    headers={"Content-Disposition": f'attachment; filename="{rid}-{name}"'})


@router.get("/{rid}/qtable.npz", response_class=Response,
            responses={200: content("application/octet-stream", binary=True), 404: {"description": "no such run"}})
def run_qtable(services: ServicesDep, rid: str = RunId) -> Response:
    """The run's Q-table file (q, labels, actions, version, meta: as ``GET /api/qtable.npz``)."""
    return _download(services, rid, "qtable.npz")


@router.get("/{rid}/metrics.csv", response_class=Response,
            responses={200: content("text/csv"), 404: {"description": "no such run"}})
def run_metrics_csv(services: ServicesDep, rid: str = RunId) -> Response:
    """The run's learning curve records as CSV (the columns of ``GET /api/metrics``)."""
    return _download(services, rid, "metrics.csv")


@router.get("/{rid}/settings.json", response_model=RunInfo, responses={404: {"description": "no such run"}})
def run_settings(services: ServicesDep, rid: str = RunId) -> Response:
    """The run's record: settings, counters, LEM shifts, why it was saved (as in ``GET /api/runs``)."""
    return _download(services, rid, "settings.json")


def _number(text: str):
    if text in ("", None):
        return None
    if text in ("True", "False"):
        return text == "True"
    try:
        v = float(text)
    except ValueError:
        return None
    return int(v) if v.is_integer() and "." not in text and "e" not in text.lower() else finite(v)


@router.get("/{rid}/metrics", response_model=Metrics, responses={404: {"description": "no such run"}})
def run_metrics(services: ServicesDep, rid: str = RunId,
                max_points: int | None = Query(None, ge=2, le=100_000,
                                               description="thin to about this many records (shifts kept)")) -> Response:
    """The run's learning curve as JSON (as ``GET /api/metrics``), for the page's overlay of saved runs."""
    doc = json.loads(_file(services, rid, "settings.json"))
    reader = csv.DictReader(io.StringIO(_file(services, rid, "metrics.csv").decode()))
    rows = [{k: _number(v) for k, v in r.items()} for r in reader]
    return metrics_json(rows, {"shifts": doc.get("shifts", []), "stages": doc.get("stages", 0)}, max_points)
