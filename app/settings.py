"""Settings, validated with pydantic: the server's (``ServeSettings``, also read from
``LEMSOCCER_*`` environment variables by pydantic-settings) and the trainer's
(``TrainSettings``, what ``PUT /api/settings`` and the viser controls accept).

``TrainSettings`` covers the knobs a student turns while watching: the curriculum,
Eqn 3's alpha and gamma, the LEM check interval dt, the seed, the state mapper and its
noise, the number of fields and the speed (``mode``), and in watch mode which policy
drives the robot. Bad values are refused with a reason and change nothing. It is
generated from ``TrainConfig``'s fields (app/train_fields.py): each setting's type,
default and description come from there, its range and choices from ``EXTRAS``.
"""
from __future__ import annotations

import dataclasses
from typing import Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, create_model
from pydantic_settings import BaseSettings, SettingsConfigDict

from core.learning.config import TrainConfig

from .ports import is_loopback
from .train_fields import DASHBOARD_ONLY, MAX_FIELDS, MODES, POLICIES, specs

__all__ = ["CONFIG_SETTINGS", "MAX_FIELDS", "MODES", "POLICIES", "ServeEnvironment", "ServeSettings", "SettingsPatch",
           "TrainSettings", "WATCH_HZ_RANGE", "setting_rows", "settings_models", "train_config"]


class _TrainSettingsBase(BaseModel):
    model_config = ConfigDict(extra="forbid")

    def merged(self, changes: dict) -> "TrainSettings":
        """A validated copy with ``changes`` applied (raises pydantic.ValidationError)."""
        return type(self).model_validate({**self.model_dump(), **changes})


class _PatchBase(BaseModel):
    model_config = ConfigDict(extra="forbid")

    def changes(self) -> dict:
        return self.model_dump(exclude_none=True)


def setting_rows(fields=None) -> list[tuple[str, object, object, dict, str]]:
    """(name, annotation, default, limits, description) of every dashboard setting: the
    TrainConfig fields it offers (``fields``: TrainConfig's by default), then
    ``DASHBOARD_ONLY``."""
    rows = []
    for s in specs(fields):
        if s.extra.dashboard:
            annotation = s.type if s.extra.choices is None else Literal[tuple(s.extra.choices)]
            if s.optional and s.extra.choices is not None:
                annotation = Optional[annotation]
            rows.append((s.name, annotation, s.default, s.extra.limits, s.doc))
    for name, (choices, default, doc) in DASHBOARD_ONLY.items():
        rows.append((name, Literal[tuple(choices)], default, {}, doc))
    return rows


def settings_models(fields=None) -> tuple[type[BaseModel], type[BaseModel]]:
    """(TrainSettings, SettingsPatch) from ``setting_rows(fields)``: the settings, and the
    body of ``PUT /api/settings`` (the same fields and ranges, each optional)."""
    rows = setting_rows(fields)
    full = {name: (annotation, Field(... if default is dataclasses.MISSING else default, description=doc, **limits))
            for name, annotation, default, limits, doc in rows}
    some = {name: (Optional[annotation], Field(None, description=doc, **limits))
            for name, annotation, _, limits, doc in rows}
    settings = create_model("TrainSettings", __base__=_TrainSettingsBase, __module__=__name__,
                            __doc__="Everything the background worker accepts. Unknown keys are refused.", **full)
    patch = create_model("SettingsPatch", __base__=_PatchBase, __module__=__name__,
                         __doc__="Body of ``PUT /api/settings``: any subset of ``TrainSettings``.", **some)
    return settings, patch


TrainSettings, SettingsPatch = settings_models()
CONFIG_SETTINGS = tuple(s.name for s in specs() if s.extra.dashboard)
"The settings that are TrainConfig fields (passed on to the trainer), in TrainConfig's order."


def train_config(s: TrainSettings) -> TrainConfig:
    """The trainer's config: every TrainConfig setting of ``s`` (one field in watch mode)."""
    given = {k: getattr(s, k) for k in CONFIG_SETTINGS}
    return TrainConfig(**{**given, "fields": 1 if s.mode == "watch" else s.fields}).validate()


WATCH_HZ_RANGE = (1.0, 240.0)
"chosen: watch mode's pace, primitives a second (30: real time); the dashboard's choices lie within."


class ServeSettings(BaseModel):
    """How ``lemsoccer serve`` runs. ``ServeSettings(...)`` takes the values given;
    ``ServeSettings.from_env(...)`` also reads every field from a ``LEMSOCCER_<NAME>``
    environment variable (pydantic-settings, ``ServeEnvironment``)."""

    model_config = ConfigDict(extra="forbid")

    host: str = "127.0.0.1"
    "Address both servers bind (127.0.0.1: this machine only)."
    port: int = Field(8000, ge=0, le=65535)
    "Port of the FastAPI app and dashboard (0: any free port)."
    viser_port: int = Field(8080, ge=0, le=65535)
    "Port of the viser 3-D scene (0: any free port)."
    snapshot_hz: float = Field(5.0, gt=0.0, le=60.0)
    "Fast mode: views refreshed from snapshots this many times a second."
    watch_hz: float = Field(30.0, gt=0.0, le=WATCH_HZ_RANGE[1])
    "Watch mode: primitives per second (paper: one every 33 ms)."
    switch_interval_s: float = Field(0.001, gt=0.0, le=0.1)
    "sys.setswitchinterval while serving: short, so the idle servers answer quickly."
    step_budget_s: float = Field(10.0, gt=0.0, le=600.0)
    "A step command (one action or attempt) stops after this long (its status says so)."
    max_streams: int = Field(256, ge=1, le=10_000)
    "Event streams open at once; one more is refused (429)."
    stream_max_s: float = Field(600.0, gt=0.0, le=86_400.0)
    "An event stream ends after this long; the browser's EventSource reconnects at once."
    run_dir: str | None = None
    "Folder of the run's checkpoints (app/checkpoints.py); None: no checkpoints (``serve`` passes runs/serve)."
    checkpoint_interval_s: float = Field(60.0, ge=0.0, le=86_400.0)
    "A checkpoint this often while something changes, and on the way out (0: never)."
    autostart: bool = False
    "Start training as soon as the servers are up (False: wait for start, saying so in the status)."
    viser: bool = True
    "Run the viser scene (tests of the API alone turn it off)."
    token: str | None = Field(None, min_length=8, pattern=r"^\S+$")
    """Required by every control, settings and upload endpoint when set (``Authorization:
    Bearer <token>`` or ``X-Token``); ``serve`` refuses to bind anything but loopback
    without one. Printable, no spaces, at least 8 characters."""
    viser_controls: bool | None = None
    "Show the viser panel's controls (None: on loopback yes, exposed no: the viser port has no token)."
    lessons_dir: str | None = None
    "A folder of lesson files to offer instead of the lessons that ship with lem-soccer (docs/lessons.md)."

    @property
    def exposed(self) -> bool:
        """Bound to an address other machines can reach."""
        return not is_loopback(self.host)

    @property
    def show_viser_controls(self) -> bool:
        return (not self.exposed) if self.viser_controls is None else self.viser_controls

    @classmethod
    def from_env(cls, **overrides) -> "ServeSettings":
        """The settings from ``LEMSOCCER_<NAME>`` variables (unset or empty: the default),
        ``overrides`` that are not None taking precedence."""
        given = {k: v for k, v in overrides.items() if v is not None}
        return cls(**dict(ServeEnvironment(**given)))


class ServeEnvironment(BaseSettings, ServeSettings):
    """``ServeSettings`` that reads the environment (pydantic-settings): only ``from_env``
    builds one, so a ``ServeSettings(...)`` of a test never picks up the shell's variables."""

    model_config = SettingsConfigDict(env_prefix="LEMSOCCER_", env_ignore_empty=True, extra="forbid",
                                      title="ServeSettings")  # the name its validation errors give
