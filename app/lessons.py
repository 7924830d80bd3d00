"""Lessons: the paper's arguments as experiments a class runs in the dashboard.

A lesson is a JSON file in the project's ``lessons/`` folder (installed as the package
data ``app.lessondata``), one file a lesson, no code: its title and paper section, the
dashboard settings it loads, what to do and what to see, one question with its answer,
and optionally comparison runs trained alongside (overlaid on the learning curve) and
evaluations to run (beside the learner, with trajectories drawn on the top view).
docs/lessons.md says how to write one; ``Lesson`` below is the schema, and
``load_lessons`` refuses a file that does not follow it, naming the file and the field.
"""
from __future__ import annotations

import dataclasses
import json
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from core.experiments.controllers import CONTROLLERS
from core.learning.config import TrainConfig
from core.sim.robot import ROBOTS

from .settings import SettingsPatch, TrainSettings, train_config

PANELS = ("scene", "status", "controls", "camera", "curriculum", "curve", "q-heatmap", "evaluate", "runs",
          "legend", "lesson")
"The dashboard's panels (their ``data-panel`` names): a lesson's step may point at one."
MAX_COMPARISONS = 3
"chosen: comparison runs trained alongside at most; each one slows the learner by about its own cost."
LABEL = r"^[A-Za-z0-9][A-Za-z0-9 .,=+()/-]{0,39}$"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Step(_Strict):
    do: str = Field(min_length=1, description="what the student does, in one or two sentences")
    panel: Literal[PANELS] | None = Field(None, description="the panel this step is about (highlighted on the page)")


class Comparison(_Strict):
    label: str = Field(pattern=LABEL, description="its name on the curve and in evaluations' ``table``")
    settings: dict[str, Any] = Field(description="TrainConfig fields that differ from the lesson's run "
                                                 "(e.g. curriculum, actions, gamma, stop_after)")
    note: str = Field("", description="what it stands for, in a few words")


class Evaluation(_Strict):
    label: str = Field(pattern=LABEL, description="its name in the lesson's results")
    controller: Literal[CONTROLLERS] = Field("learned", description="learned (a Q-table, greedy) or a baseline")
    table: str = Field("learner", description="for learned: 'learner' or a comparison's label")
    robot: Literal[ROBOTS] | None = Field(None, description="the robot preset to evaluate on (None: the run's)")
    episodes: int = Field(200, ge=1, le=5000, description="paper starts, the same for every evaluation")
    trajectories: int = Field(1, ge=0, le=5, description="attempts whose paths are drawn on the top view")


class Lesson(_Strict):
    id: str = Field(pattern=r"^[a-z0-9-]{1,24}$", description="its id: /?lesson=ID opens it")
    title: str = Field(min_length=1, description="its title, as the lesson list shows it")
    section: str = Field(min_length=1, description="the paper's section, table or figure it runs")
    summary: str = Field(min_length=1, description="the argument in one sentence")
    settings: dict[str, Any] = Field(description="dashboard settings (PUT /api/settings fields) over the defaults")
    place: bool = Field(False, description="the top view lets the student drag robot and ball (watch mode)")
    steps: list[Step] = Field(min_length=1, description="what to do, in order")
    see: str = Field(min_length=1, description="what the student should see")
    question: str = Field(min_length=1, description="one question for the class")
    answer: str = Field(min_length=1, description="its answer (the page hides it until asked)")
    comparisons: list[Comparison] = Field([], max_length=MAX_COMPARISONS,
                                          description="runs trained alongside the lesson's run, same budget")
    evaluations: list[Evaluation] = Field([], description="run one after the other by the lesson panel's button")

    @model_validator(mode="after")
    def _check(self) -> "Lesson":
        base = self.train_settings()  # raises ValueError naming a bad setting
        labels = [c.label for c in self.comparisons]
        if len(set(labels)) != len(labels) or "learner" in labels:
            raise ValueError("comparison labels must be unique and not 'learner'")
        for c in self.comparisons:
            comparison_config(base, c)
        names = [e.label for e in self.evaluations]
        if len(set(names)) != len(names):
            raise ValueError("evaluation labels must be unique (they name the results)")
        if self.comparisons and base.mode != "fast":
            raise ValueError("comparison runs train in fast mode only: set mode 'fast'")
        for e in self.evaluations:
            if e.table != "learner" and e.table not in labels:
                raise ValueError(f"evaluation {e.label!r}: table {e.table!r} is neither 'learner' nor a comparison "
                                 f"({', '.join(labels) or 'none'})")
            if e.table != "learner" and e.controller != "learned":
                raise ValueError(f"evaluation {e.label!r}: a table is evaluated with controller 'learned'")
        if self.place and base.mode != "watch":
            raise ValueError("place needs mode 'watch' (the robot and ball are placed on the watched field)")
        if self.place and base.policy == "learn":
            raise ValueError("place needs a fixed policy (greedy, uploaded, servo1, servo2, fuzzy), not 'learn'")
        return self

    def train_settings(self) -> TrainSettings:
        """The dashboard settings this lesson loads: the defaults with its own on top."""
        try:
            patch = SettingsPatch.model_validate(self.settings)
            return TrainSettings().merged(patch.changes())
        except ValidationError as exc:
            where, msg = _first_error(exc, strip=False)
            raise ValueError(f"settings.{where}: {msg}" if where else f"settings: {msg}") from None

    def brief(self) -> dict:
        return {"id": self.id, "title": self.title, "section": self.section, "summary": self.summary}


def comparison_config(settings: TrainSettings, c: Comparison) -> TrainConfig:
    """A comparison run's trainer config: the lesson run's (all its fields, even in watch
    mode) with the comparison's own settings on top; ValueError naming a bad one."""
    base = train_config(settings.merged({"mode": "fast"}))
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    unknown = sorted(set(c.settings) - names)
    if unknown:
        raise ValueError(f"comparison {c.label!r}: unknown settings {', '.join(unknown)}")
    try:
        return dataclasses.replace(base, **c.settings).validate()
    except (TypeError, ValueError) as exc:
        raise ValueError(f"comparison {c.label!r}: {exc}") from None


def lesson_folder() -> Path:
    """The installed lessons (app/lessondata/), else the repo's lessons/ beside app/."""
    here = Path(__file__).resolve().parent
    for folder in (here / "lessondata", here.parent / "lessons"):
        if folder.is_dir():
            return folder
    raise FileNotFoundError(f"no lessons folder: looked in {here / 'lessondata'} and {here.parent / 'lessons'}")


def read_lesson(path: Path) -> Lesson:
    """One lesson file, or ValueError naming the file and what is wrong."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
        return Lesson.model_validate(doc)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON ({exc})") from None
    except ValidationError as exc:
        where, msg = _first_error(exc)
        raise ValueError(f"{path}: {where}: {msg}" if where else f"{path}: {msg}") from None


def _first_error(exc: ValidationError, strip: bool = True) -> tuple[str, str]:
    """(where, what) of a validation's first error: its dotted location and message (without
    pydantic's 'Value error, ' prefix unless ``strip`` is False)."""
    err = exc.errors()[0]
    msg = str(err.get("msg", ""))
    return ".".join(str(x) for x in err.get("loc", ())), msg.removeprefix("Value error, ") if strip else msg


@lru_cache(maxsize=4)
def load_lessons(folder: str | None = None) -> dict[str, Lesson]:
    """Every lesson of the folder, by id, in file-name order; ValueError on a bad file or a
    repeated id (``create_app`` loads them, so the server does not start with a broken lesson)."""
    root = Path(folder) if folder else lesson_folder()
    if not root.is_dir():
        raise FileNotFoundError(f"no lessons folder {root}")
    paths = sorted(root.glob("*.json"), key=lambda p: (len(p.name.split("-")[0]), p.name))
    if not paths:
        raise FileNotFoundError(f"no lesson files (*.json) in {root}")
    out: dict[str, Lesson] = {}
    for path in paths:
        lesson = read_lesson(path)
        if lesson.id in out:
            raise ValueError(f"{path}: lesson id {lesson.id!r} is used twice")
        out[lesson.id] = lesson
    return out
