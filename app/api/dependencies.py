"""Dependencies of the routers: the running services, injected with ``Depends`` (tests
replace them through ``app.dependency_overrides``), each declared once as an
``Annotated`` alias that the routes name as a parameter's type (``worker: WorkerDep``)."""
from __future__ import annotations

import asyncio
from typing import Annotated

from fastapi import Depends, HTTPException, Request

from ..lessons import load_lessons
from ..services import Services
from ..settings import ServeSettings
from ..worker import Busy, Conflict, Refused, TrainingWorker
from .security import require_token

COMMAND_TIMEOUT_S = 120.0  # one attempt on 4096 fields is the slowest command


def get_services(request: Request) -> Services:
    return request.app.state.services


def get_serve_settings(request: Request) -> ServeSettings:
    """The server's settings (pydantic; from the command line and ``LEMSOCCER_*`` variables)."""
    return request.app.state.services.settings


def get_worker(request: Request) -> TrainingWorker:
    return request.app.state.services.worker


def get_lessons(request: Request) -> dict:
    """The lessons this server offers (``--lessons DIR``, else the built-in ones), by id."""
    return load_lessons(request.app.state.services.settings.lessons_dir)


ServicesDep = Annotated[Services, Depends(get_services)]
LessonsDep = Annotated[dict, Depends(get_lessons)]
ServeSettingsDep = Annotated[ServeSettings, Depends(get_serve_settings)]
WorkerDep = Annotated[TrainingWorker, Depends(get_worker)]
TOKEN_REQUIRED = Depends(require_token)
"In ``dependencies=[TOKEN_REQUIRED]`` of every router or route that changes something (app/api/security.py)."


async def run_command(worker: TrainingWorker, name: str, *args):
    """Queue a worker command and wait for it without blocking the event loop; a refusal
    becomes 409 (wrong run state) or 400 (bad request) with the reason."""
    fut = worker.submit(name, *args)
    try:
        return await asyncio.wait_for(asyncio.wrap_future(fut), COMMAND_TIMEOUT_S)
    except Conflict as exc:
        raise HTTPException(status_code=409, detail=str(exc)) from None
    except Busy as exc:
        raise HTTPException(status_code=429, detail=str(exc), headers={"Retry-After": "1"}) from None
    except Refused as exc:
        raise HTTPException(status_code=400, detail=str(exc)) from None
    except asyncio.TimeoutError:
        raise HTTPException(status_code=504, detail=f"{name} did not finish in {COMMAND_TIMEOUT_S:.0f} s") from None
