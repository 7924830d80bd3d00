"""Training settings: read them, change any subset (validated; a refusal changes nothing)."""
from __future__ import annotations

from fastapi import APIRouter

from ...settings import SettingsPatch, TrainSettings
from ..dependencies import TOKEN_REQUIRED, WorkerDep, run_command

router = APIRouter(prefix="/api", tags=["settings"])


@router.get("/settings", response_model=TrainSettings)
async def get_settings(worker: WorkerDep) -> dict:
    return worker.snapshot.settings


@router.put("/settings", response_model=TrainSettings, dependencies=[TOKEN_REQUIRED])
async def put_settings(patch: SettingsPatch, worker: WorkerDep) -> dict:
    """Change any of the settings. Out-of-range or unknown values: 422 with the reason;
    values that cannot be applied now (e.g. the uploaded policy without a table): 400.
    curriculum, seed, mapper and noise start a new experiment; fields and mode keep
    what was learned; alpha, gamma and dt apply at once."""
    return (await run_command(worker, "settings", patch.changes())).settings
