"""Settings, validated with pydantic: the server's (``ServeSettings``) and the trainer's
(``TrainSettings``, what ``PUT /api/settings`` and the viser controls accept).

``TrainSettings`` covers the knobs a student turns while watching: the curriculum,
Eqn 3's alpha and gamma, the LEM check interval dt, the seed, the state mapper and its
noise, the number of fields and the speed (``mode``), and in watch mode which policy
drives the robot. Bad values are refused with a reason and change nothing.
"""
from __future__ import annotations

import os
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from core.learning.config import TrainConfig
from core.params import LearningParams

from .ports import is_loopback

MODES = ("watch", "fast")
"watch: one field in real time (30 Hz), every primitive drawn; fast: all fields at full speed."
POLICIES = ("learn", "greedy", "servo1", "servo2", "fuzzy", "uploaded")
"""Who drives the robot in watch mode: learn (LEM's random exploration, learning),
greedy (the learned Q-table, no learning), the baseline controllers of paper 7
(servo1, servo2, fuzzy) or an uploaded Q-table (greedy)."""
MAX_FIELDS = 4096
"chosen: the dashboard's limit on fields (the headless trainer allows 65536)."


class TrainSettings(BaseModel):
    """Everything the background worker accepts. Unknown keys are refused."""

    model_config = ConfigDict(extra="forbid")

    curriculum: Literal["lem-goal-size", "lem-ball-position", "none"] = "lem-goal-size"
    "LEM on goal size (paper Fig 8), on ball position (Fig 9), or none (starts anywhere)."
    alpha: float = Field(LearningParams.alpha, gt=0.0, le=1.0)
    "Learning rate of Eqn 3."
    gamma: float = Field(LearningParams.gamma, gt=0.0, lt=1.0)
    "Discount factor (paper 4.1c: 0.8)."
    dt: int = Field(LearningParams.dt, ge=1, le=10_000_000)
    "LEM check interval in state-change steps (paper 6.1: 3000)."
    seed: int = Field(0, ge=0, le=2**32 - 1)
    "Seed of the trainer's random generator (and of the watch-mode start sequence)."
    mapper: Literal["geometric", "vision"] = "geometric"
    "geometric (exact projection) or vision (OpenCV image)."
    noise: Literal["none", "paper"] = "none"
    "Sensor noise preset (paper 7b)."
    fields: int = Field(TrainConfig.fields, ge=1, le=MAX_FIELDS)
    "Fields simulated side by side in fast mode (watch mode always shows one)."
    mode: Literal["watch", "fast"] = "fast"
    "watch (one field, 30 Hz) or fast (all fields, full speed)."
    policy: Literal["learn", "greedy", "servo1", "servo2", "fuzzy", "uploaded"] = "learn"
    "Watch mode only: who drives the robot."

    def merged(self, changes: dict) -> "TrainSettings":
        """A validated copy with ``changes`` applied (raises pydantic.ValidationError)."""
        return TrainSettings.model_validate({**self.model_dump(), **changes})


class SettingsPatch(BaseModel):
    """Body of ``PUT /api/settings``: any subset of ``TrainSettings``."""

    model_config = ConfigDict(extra="forbid")

    curriculum: Literal["lem-goal-size", "lem-ball-position", "none"] | None = None
    alpha: float | None = Field(None, gt=0.0, le=1.0)
    gamma: float | None = Field(None, gt=0.0, lt=1.0)
    dt: int | None = Field(None, ge=1, le=10_000_000)
    seed: int | None = Field(None, ge=0, le=2**32 - 1)
    mapper: Literal["geometric", "vision"] | None = None
    noise: Literal["none", "paper"] | None = None
    fields: int | None = Field(None, ge=1, le=MAX_FIELDS)
    mode: Literal["watch", "fast"] | None = None
    policy: Literal["learn", "greedy", "servo1", "servo2", "fuzzy", "uploaded"] | None = None

    def changes(self) -> dict:
        return self.model_dump(exclude_none=True)


class ServeSettings(BaseModel):
    """How ``lemsoccer serve`` runs; every field can also come from a ``LEMSOCCER_<NAME>``
    environment variable (the FastAPI settings pattern, without the extra package)."""

    model_config = ConfigDict(extra="forbid")

    host: str = "127.0.0.1"
    "Address both servers bind (127.0.0.1: this machine only)."
    port: int = Field(8000, ge=0, le=65535)
    "Port of the FastAPI app and dashboard (0: any free port)."
    viser_port: int = Field(8080, ge=0, le=65535)
    "Port of the viser 3-D scene (0: any free port)."
    snapshot_hz: float = Field(5.0, gt=0.0, le=60.0)
    "Fast mode: views refreshed from snapshots this many times a second."
    watch_hz: float = Field(30.0, gt=0.0, le=240.0)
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
    autostart: bool = True
    "Start training as soon as the servers are up."
    viser: bool = True
    "Run the viser scene (tests of the API alone turn it off)."
    token: str | None = Field(None, min_length=8, pattern=r"^\S+$")
    """Required by every control, settings and upload endpoint when set (``Authorization:
    Bearer <token>`` or ``X-Token``); ``serve`` refuses to bind anything but loopback
    without one. Printable, no spaces, at least 8 characters."""
    viser_controls: bool | None = None
    "Show the viser panel's controls (None: on loopback yes, exposed no: the viser port has no token)."

    @property
    def exposed(self) -> bool:
        """Bound to an address other machines can reach."""
        return not is_loopback(self.host)

    @property
    def show_viser_controls(self) -> bool:
        return (not self.exposed) if self.viser_controls is None else self.viser_controls

    @classmethod
    def from_env(cls, **overrides) -> "ServeSettings":
        values = {}
        for name in cls.model_fields:
            raw = os.environ.get(f"LEMSOCCER_{name.upper()}")
            if raw:  # unset or empty: the default
                values[name] = raw
        values.update({k: v for k, v in overrides.items() if v is not None})
        return cls.model_validate(values)
