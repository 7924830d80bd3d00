"""Train's parameters, declared once: every ``TrainConfig`` field (its name, type, default
and one-line docstring, from ``core.learning.config.config_fields``) becomes a flag of
``lemsoccer train`` (``add_config_flags``) and a dashboard setting (``TrainSettings`` in
app/settings.py, built from ``specs``). A new TrainConfig field is a new flag and a new
setting with nothing else to write; ``EXTRAS`` holds only what TrainConfig cannot say.
"""
from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from dataclasses import dataclass, field

from core.learning.config import TrainConfig, config_fields
from core.learning.lem import CURRICULA
from core.learning.runner import ACTION_MODES
from core.perception.factory import MAPPERS, NOISES
from core.sim.robot import ROBOTS

MAX_FIELDS = 4096
"chosen: the dashboard's limit on fields (the headless trainer allows 65536)."
MODES = ("watch", "fast")
"watch: one field in real time (30 Hz), every primitive drawn; fast: all fields at full speed."
POLICIES = ("learn", "greedy", "servo1", "servo2", "fuzzy", "uploaded")
"""Who drives the robot in watch mode: learn (LEM's random exploration, learning),
greedy (the learned Q-table, no learning), the baseline controllers of paper 7
(servo1, servo2, fuzzy) or an uploaded Q-table (greedy)."""


AS_CONFIG = "<TrainConfig's default>"
"Extra.flag_default of a flag whose default is TrainConfig's."


@dataclass(frozen=True)
class Extra:
    """What a TrainConfig field needs beyond its type, default and docstring."""

    choices: tuple | None = None
    "The allowed values (a flag's choices, a setting's Literal)."
    limits: dict = field(default_factory=dict)
    "The dashboard's range, as pydantic Field bounds (gt, ge, lt, le)."
    dashboard: bool = True
    "Offered by the dashboard (False: a parameter of headless runs only)."
    flag_default: object = AS_CONFIG
    "The train flag's own default, where it differs from TrainConfig's."
    flag_note: str = ""
    "Added to the flag's help."


EXTRAS = {
    "curriculum": Extra(choices=CURRICULA),
    "steps": Extra(dashboard=False),
    "seed": Extra(limits=dict(ge=0, le=2**32 - 1)),
    "fields": Extra(limits=dict(ge=1, le=MAX_FIELDS)),
    "mapper": Extra(choices=MAPPERS),
    "noise": Extra(choices=NOISES),
    "robot": Extra(choices=ROBOTS),
    "delay_frames": Extra(dashboard=False),
    "alpha": Extra(limits=dict(gt=0.0, le=1.0)),
    "gamma": Extra(limits=dict(gt=0.0, lt=1.0)),
    "dt": Extra(limits=dict(ge=1, le=10_000_000)),
    "stop_after": Extra(dashboard=False),
    "explore_epsilon": Extra(dashboard=False),
    "workers": Extra(dashboard=False, flag_default=2, flag_note="same seed and workers, same Q-table"),
    "chunk": Extra(dashboard=False),
    "metrics_cap": Extra(dashboard=False),
    "checkpoint_every": Extra(dashboard=False, flag_default=5_000_000, flag_note="into OUT/checkpoints/"),
    "actions": Extra(choices=ACTION_MODES),
}
"Per TrainConfig field; a field not named here is a plain flag and a dashboard setting."

DASHBOARD_ONLY = {
    "mode": (MODES, "fast", "watch (one field, 30 Hz) or fast (all fields, full speed)."),
    "policy": (POLICIES, "learn", "Watch mode only: who drives the robot."),
}
"Settings of the dashboard alone (choices, default, docstring), after the TrainConfig ones."


@dataclass(frozen=True)
class Spec:
    """One TrainConfig field with its extras: everything a flag or a setting is built from."""

    name: str
    type: object  # the resolved annotation, e.g. int or int | None
    default: object  # dataclasses.MISSING: none
    doc: str
    extra: Extra

    @property
    def base(self) -> type:
        """The type without ``None``: int for ``int | None``."""
        args = [a for a in typing.get_args(self.type) if a is not type(None)]
        return args[0] if self.optional and len(args) == 1 else self.type

    @property
    def optional(self) -> bool:
        return typing.get_origin(self.type) in (typing.Union, types.UnionType) and type(None) in typing.get_args(
            self.type)

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    @property
    def flag_default(self):
        return self.default if self.extra.flag_default is AS_CONFIG else self.extra.flag_default


def specs(fields=None) -> list[Spec]:
    """A Spec per (name, type, default, docstring) of ``fields`` (default: TrainConfig's).
    A type given as a string (TrainConfig's postponed annotations) is resolved."""
    rows = config_fields() if fields is None else fields
    hints = typing.get_type_hints(TrainConfig)
    out = []
    for name, annotation, default, doc in rows:
        if isinstance(annotation, str):
            if name not in hints:
                raise TypeError(f"cannot resolve the annotation {annotation!r} of {name}")
            annotation = hints[name]
        out.append(Spec(name, annotation, default, doc, EXTRAS.get(name, Extra())))
    return out


def _shown(value) -> str:
    return f"{value:,}" if isinstance(value, int) and not isinstance(value, bool) else str(value)


def add_config_flags(parser: argparse.ArgumentParser, fields=None) -> list[str]:
    """One flag per field (``--delay-frames`` for delay_frames), typed, with its choices,
    default and docstring as help; returns the dests (the field names)."""
    names = []
    for s in specs(fields):
        default = s.flag_default
        notes = [] if default is None or default is dataclasses.MISSING else [f"default {_shown(default)}"]
        notes += [s.extra.flag_note] if s.extra.flag_note else []
        help_text = s.doc.rstrip(".") + (f" ({'; '.join(notes)})" if notes else "")
        kwargs: dict = {"help": help_text.replace("%", "%%"), "dest": s.name}
        if default is dataclasses.MISSING:
            kwargs["required"] = True
        else:
            kwargs["default"] = default
        if s.base is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif s.base is not str:
            kwargs["type"] = s.base
        if s.extra.choices is not None:
            kwargs["choices"] = list(s.extra.choices)
        parser.add_argument(s.flag, **kwargs)
        names.append(s.name)
    return names
