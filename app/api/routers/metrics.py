"""The learning curve records (one every dt updates): JSON or CSV."""
from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Query, Response
from fastapi.responses import JSONResponse

from ...commands.train import METRIC_COLUMNS
from ...checkpoints import metrics_csv
from ...gui import curve_rows
from ...snapshot import finite
from ..dependencies import WorkerDep
from ..schemas import Metrics, content

router = APIRouter(prefix="/api", tags=["metrics"])


@router.get("/metrics", response_model=Metrics, responses={200: content("text/csv")})
def metrics(worker: WorkerDep, format: Literal["json", "csv"] = "json",
            max_points: int | None = Query(None, ge=2, le=100_000,
                                           description="thin to about this many records (shifts kept)")) -> Response:
    """Columns: step, updates, stage, sum_max_q (over S1+S2+S3, paper Fig 8),
    sum_max_q_stage, delta_q (Eqn 5), delta_q_all, epsilon (Eqn 8), shifted, attempts,
    success_recent: JSON (``Metrics``) or, with ``format=csv``, a CSV file. A plain
    ``def``: FastAPI runs it in its thread pool, so a long history never holds up the
    event loop; the records are sent as they are (not validated one by one)."""
    snap = worker.snapshot
    if format == "csv":
        rows = snap.metric_rows()
        if max_points is not None:
            rows = curve_rows(rows, max_points, snap.learner["shifts"])
        return Response(metrics_csv(rows), media_type="text/csv",
                        headers={"Content-Disposition": 'attachment; filename="metrics.csv"'})
    return metrics_json(snap.metric_rows(), snap.learner, max_points)


def metrics_json(rows: list[dict], learner: dict, max_points: int | None) -> JSONResponse:
    """A trainer's curve records as ``Metrics`` JSON (NaN as null), thinned to ``max_points``
    (its LEM shifts kept): the learner's here, a lesson comparison run's in lessons.py."""
    total = len(rows)
    if max_points is not None:
        rows = curve_rows(rows, max_points, learner["shifts"])
    clean = [{k: (finite(r[k]) if isinstance(r.get(k), float) else r.get(k)) for k in METRIC_COLUMNS} for r in rows]
    return JSONResponse({"columns": METRIC_COLUMNS, "count": len(clean), "total": total,
                         "shifts": learner["shifts"], "stages": learner["stages"], "metrics": clean})
