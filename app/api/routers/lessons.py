"""Lessons (app/lessons.py): list them, read one, start one, see the one in progress with
its comparison runs and their learning curves, end it; and placing robot and ball on the
watched field (the robot's-eye lesson)."""
from __future__ import annotations

from fastapi import APIRouter, HTTPException, Path, Query

from ...lessons import Lesson
from ..dependencies import TOKEN_REQUIRED, LessonsDep, WorkerDep, run_command
from ..schemas import CurrentLesson, LessonStarted, Lessons, Metrics, Place, Status
from .metrics import metrics_json

router = APIRouter(prefix="/api", tags=["lessons"])
LessonId = Path(pattern=r"^[a-z0-9-]{1,24}$", description="a lesson's id, as GET /api/lessons lists it")


def _lesson(lessons: dict, lesson_id: str):
    if lesson_id not in lessons:
        raise HTTPException(status_code=404, detail=f"no lesson {lesson_id!r}; the lessons are {', '.join(lessons)}")
    return lessons[lesson_id]


@router.get("/lessons", response_model=Lessons)
def lessons(offered: LessonsDep) -> dict:
    """Every lesson, in order: id, title, the paper's section, its argument in one sentence."""
    return {"lessons": [x.brief() for x in offered.values()]}


@router.get("/lessons/current", response_model=CurrentLesson)
def current(worker: WorkerDep) -> dict:
    """The lesson in progress (null: none), whole, and its comparison runs' counters."""
    snap = worker.snapshot
    return {"lesson": None if snap.lesson is None else snap.lesson.model_dump(),
            "comparisons": [c.summary() for c in snap.comparisons]}


@router.get("/lessons/current/comparisons/{label}/metrics", response_model=Metrics,
            responses={404: {"description": "no comparison run of that label"}})
def comparison_metrics(worker: WorkerDep, label: str = Path(max_length=40),
                       max_points: int | None = Query(None, ge=2, le=100_000,
                                                      description="thin to about this many records (shifts kept)")):
    """A comparison run's learning curve (as ``GET /api/metrics``), for the page's overlay."""
    found = worker.snapshot.comparison(label)
    if found is None:
        raise HTTPException(status_code=404, detail=f"no comparison run {label!r} in the current lesson")
    return metrics_json(found.metric_rows(), found.learner, max_points)


@router.get("/lessons/{lesson_id}", response_model=Lesson, responses={404: {"description": "no such lesson"}})
def lesson(offered: LessonsDep, lesson_id: str = LessonId) -> dict:
    """One lesson, whole: settings, steps, what to see, the question and its answer,
    comparison runs and evaluations (the schema: docs/lessons.md)."""
    return _lesson(offered, lesson_id).model_dump()


@router.post("/lessons/{lesson_id}/start", response_model=LessonStarted, dependencies=[TOKEN_REQUIRED],
             responses={404: {"description": "no such lesson"}})
async def start(worker: WorkerDep, offered: LessonsDep, lesson_id: str = LessonId) -> dict:
    """Load a lesson: the current run (and the comparison runs of a lesson before) is saved
    first (``GET /api/runs``), then its settings over the defaults, a fresh run and its
    comparison runs; idle at step 0 (press start)."""
    x = _lesson(offered, lesson_id)
    snap = await run_command(worker, "lesson", x)
    return {"lesson": x.model_dump(), "status": snap.status}


@router.delete("/lessons/current", response_model=Status, dependencies=[TOKEN_REQUIRED],
               responses={409: {"description": "no lesson in progress"}})
async def end(worker: WorkerDep) -> dict:
    """End the lesson: its comparison runs are saved (``GET /api/runs``); the run and its settings stay."""
    return (await run_command(worker, "end_lesson")).status


@router.post("/place", response_model=Status, dependencies=[TOKEN_REQUIRED],
             responses={400: {"description": "an impossible placement"},
                        409: {"description": "not watch mode with a fixed policy"}})
async def place(body: Place, worker: WorkerDep) -> dict:
    """Put the watched field's robot at (x, y, theta) and the ball at (x, y), metres and
    radians (the field is centred at 0, the goal on y = +1.5), and begin an attempt from
    there: the camera image and the state label follow. Watch mode with a fixed policy only."""
    return (await run_command(worker, "place", body.robot, body.ball)).status
