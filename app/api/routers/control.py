"""Run control: start, pause, resume, step (one primitive, action or attempt), reset, the
watch-mode pace (all need the token, if the server has one). Each answers with the status
after the command."""
from __future__ import annotations

from typing import Literal

from fastapi import APIRouter

from ..dependencies import TOKEN_REQUIRED, WorkerDep, run_command
from ..schemas import Pace, Status

router = APIRouter(prefix="/api/control", tags=["control"], dependencies=[TOKEN_REQUIRED])


@router.post("/start", response_model=Status)
async def start(worker: WorkerDep) -> dict:
    """Start training (from idle or paused). 409 if already running."""
    return (await run_command(worker, "start")).status


@router.post("/pause", response_model=Status)
async def pause(worker: WorkerDep) -> dict:
    """Pause after the current primitive. 409 if not running."""
    return (await run_command(worker, "pause")).status


@router.post("/resume", response_model=Status)
async def resume(worker: WorkerDep) -> dict:
    """Resume a paused run. 409 if running or never started."""
    return (await run_command(worker, "resume")).status


@router.post("/step", response_model=Status)
async def step(worker: WorkerDep, unit: Literal["primitive", "action", "attempt"] = "primitive") -> dict:
    """Advance by one primitive (one 33 ms time step, ``tick`` + 1), until field 0's action
    has ended, or until its attempt has ended; then paused. 409 while running."""
    return (await run_command(worker, "step", unit)).status


@router.post("/reset", response_model=Status)
async def reset(worker: WorkerDep) -> dict:
    """A new experiment from the current settings: fresh Q-table, stage 1, idle. The run
    before is saved first (``GET /api/runs``)."""
    return (await run_command(worker, "reset")).status


@router.post("/replay", response_model=Status)
async def replay(worker: WorkerDep) -> dict:
    """Watch mode with a fixed policy: put robot and ball back at this attempt's start."""
    return (await run_command(worker, "replay")).status


@router.put("/pace", response_model=Status)
async def pace(body: Pace, worker: WorkerDep) -> dict:
    """Watch mode's speed: ``watch_hz`` primitives a second (30: the paper's real time, one
    per 33 ms; more to see more attempts, fewer to follow each step). Fast mode ignores it."""
    return (await run_command(worker, "pace", body.watch_hz)).status
