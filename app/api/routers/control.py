"""Run control: start, pause, resume, step (one primitive, action or attempt), reset (all need
the token, if the server has one)."""
from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Depends

from ..dependencies import get_worker, run_command
from ..security import require_token

router = APIRouter(prefix="/api/control", tags=["control"], dependencies=[Depends(require_token)])


@router.post("/start")
async def start(worker=Depends(get_worker)) -> dict:
    """Start training (from idle or paused). 409 if already running."""
    return (await run_command(worker, "start")).status


@router.post("/pause")
async def pause(worker=Depends(get_worker)) -> dict:
    """Pause after the current primitive. 409 if not running."""
    return (await run_command(worker, "pause")).status


@router.post("/resume")
async def resume(worker=Depends(get_worker)) -> dict:
    """Resume a paused run. 409 if running or never started."""
    return (await run_command(worker, "resume")).status


@router.post("/step")
async def step(unit: Literal["primitive", "action", "attempt"] = "primitive", worker=Depends(get_worker)) -> dict:
    """Advance by one primitive (one 33 ms time step, ``tick`` + 1), until field 0's action
    has ended, or until its attempt has ended; then paused. 409 while running."""
    return (await run_command(worker, "step", unit)).status


@router.post("/reset")
async def reset(worker=Depends(get_worker)) -> dict:
    """A new experiment from the current settings: fresh Q-table, stage 1, idle."""
    return (await run_command(worker, "reset")).status


@router.post("/replay")
async def replay(worker=Depends(get_worker)) -> dict:
    """Watch mode with a fixed policy: put robot and ball back at this attempt's start."""
    return (await run_command(worker, "replay")).status
