"""Evaluation beside the learner: the current greedy Q-table (or a baseline) on the fixed,
seeded start set of Table 2 (core/experiments/evaluate.py), in a thread of its own."""
from __future__ import annotations

from fastapi import APIRouter, HTTPException

from ...worker import Conflict
from ..dependencies import TOKEN_REQUIRED, ServicesDep
from ..schemas import EvaluateRequest, EvaluationState

router = APIRouter(prefix="/api", tags=["evaluate"])


@router.post("/evaluate", response_model=EvaluationState, dependencies=[TOKEN_REQUIRED],
             responses={409: {"description": "an evaluation is running already"}})
def start_evaluation(services: ServicesDep, body: EvaluateRequest | None = None) -> dict:
    """Start one: ``controller`` learned (a copy of the learner's Q-table now, greedy) or
    servo1, servo2, fuzzy, random, on ``episodes`` starts (default 200 'paper' starts),
    with the run's mapper, noise and robot (``robot``: another preset). ``table``: a lesson
    comparison run's table instead of the learner's; ``trajectories``: the paths of the
    first attempts come with the result. The learner goes on training. Answers at once
    (state running); ``GET /api/evaluate`` gives the result."""
    body = body or EvaluateRequest()
    try:
        return services.evaluation.start(body.controller, body.episodes, body.seed, body.starts, body.table,
                                         body.robot, body.trajectories, body.label)
    except Conflict as exc:
        raise HTTPException(status_code=409, detail=str(exc)) from None
    except ValueError as exc:
        raise HTTPException(status_code=400, detail=str(exc)) from None


@router.get("/evaluate", response_model=EvaluationState)
def evaluation(services: ServicesDep) -> dict:
    """The evaluation's state and its result: success rate with Wilson's 95% interval, mean
    state steps of the successful attempts (as Table 2), and the last few results."""
    return services.evaluation.state()
