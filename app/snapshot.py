"""Snapshots: what the servers read of the training, copied out by the worker thread.

The worker publishes a new ``Snapshot`` after every watch-mode primitive and several
times a second in fast mode; readers (FastAPI handlers, the viser updater) only ever
read the latest one, so they never touch the live ``Trainer`` and need no lock. A
snapshot is cheap: a few scalars, copies of small arrays (the 319 x 9 Q-table is
23 kB), and a reference to the metrics list with its length (the trainer only
appends to it, or replaces it with a thinned copy).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from core.learning.lem import ALL_SEEN
from core.spaces import states as S
from core.spaces.actions import ACTION_LABELS


def finite(x):
    """JSON has no NaN: None instead."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


@dataclass(frozen=True)
class Snapshot:
    version: int
    run_state: str                 # idle | running | paused
    settings: dict
    driver: str                    # learner, or the watch-mode policy
    tick: int                      # time steps of the driver (one per step of all its fields)
    steps: int                     # primitive steps summed over the driver's fields
    updates: int
    attempts: int
    goals: int
    outs: int
    timeouts: int
    success_recent: float
    steps_per_s: float
    learner: dict                  # the trainer's counters and curriculum
    q: np.ndarray                  # (319, 9), the table shown (and followed by greedy policies)
    start_mask: np.ndarray | None  # the current LEM set S_i (None: starts anywhere)
    robot_xy: np.ndarray           # field 0
    robot_theta: float
    ball_xy: np.ndarray
    state: int
    action: int
    attempt_primitives: int
    features: dict | None          # the mapper's features of field 0 (None: not available)
    trail: tuple
    metrics: list = field(repr=False)
    metrics_n: int = 0
    message: str | None = None
    wall_time: float = field(default_factory=time.time)
    learner_q: np.ndarray | None = field(default=None, repr=False)  # the learner's table (None: it is ``q``)
    recent_n: int = 0              # attempts behind success_recent (the driver's window)
    extra: dict = field(default_factory=dict)  # the worker's own: watch_hz
    lesson: object = None          # the lesson in progress (app/lessons.py Lesson), if any
    comparisons: tuple = ()        # its comparison runs (app/comparisons.py ComparisonView)

    def comparison(self, label: str):
        """The lesson's comparison run of that label (a ``ComparisonView``), or None."""
        return next((c for c in self.comparisons if c.label == label), None)

    @property
    def learner_table(self) -> np.ndarray:
        """The learner's Q-table (``q`` is the driver's: an uploaded table in watch mode)."""
        return self.q if self.learner_q is None else self.learner_q

    @cached_property
    def status(self) -> dict:
        """The JSON of ``GET /api/status`` (built once per snapshot)."""
        s = self.state
        a = self.action
        return {
            "version": self.version, "run_state": self.run_state, "mode": self.settings["mode"],
            "driver": self.driver, "tick": self.tick, "steps": self.steps, "updates": self.updates,
            "attempts": self.attempts, "goals": self.goals, "outs": self.outs, "timeouts": self.timeouts,
            "success_recent": finite(self.success_recent), "recent_n": self.recent_n,
            "steps_per_s": round(self.steps_per_s, 1),
            "learner": self.learner,
            "field0": {
                "state": s, "state_label": S.LABELS[s], "action": a,
                "action_label": ACTION_LABELS[a] if a >= 0 else None,
                "q": [round(float(v), 6) for v in self.q[s]],
                "robot_xy": [round(float(v), 4) for v in self.robot_xy], "robot_theta": round(self.robot_theta, 4),
                "ball_xy": [round(float(v), 4) for v in self.ball_xy], "attempt_primitives": self.attempt_primitives,
            },
            "settings": self.settings, "message": self.message, "time": self.wall_time,
            "lesson": None if self.lesson is None else self.lesson.id, **self.extra,
        }

    @cached_property
    def status_json(self) -> bytes:
        """``status`` encoded once, for the status endpoint and the event stream."""
        return json.dumps(self.status, separators=(",", ":")).encode()

    @cached_property
    def sse_frame(self) -> bytes:
        """The server-sent event of this snapshot, encoded once for every open stream."""
        return b"id: %d\nevent: status\ndata: %s\n\n" % (self.version, self.status_json)

    def metric_rows(self) -> list[dict]:
        return self.metrics[: self.metrics_n]


def learner_summary(trainer) -> dict:
    cur = trainer.curriculum
    last = cur.last
    return {
        "steps": int(trainer.primitives), "updates": int(trainer.updates), "attempts": int(trainer.attempts),
        "goals": int(trainer.goals), "success_recent": finite(trainer.success_recent()),
        "recent_n": recent_count(trainer),
        "stage": int(cur.stage), "stages": int(cur.m), "converged": bool(cur.converged),
        "shifts": [dict(x) for x in cur.shifts],
        "delta_q": finite(last.get("delta_q")), "epsilon": finite(last.get("epsilon")),
        "sum_max_q": float(trainer.q.max(axis=1)[ALL_SEEN].sum()),
        "fields": int(trainer.config.fields),
    }


def recent_count(driver) -> int:
    """How many attempts the driver's success_recent is over (its window is the last 1000)."""
    recent = getattr(driver, "recent", None)
    if recent is None:
        return 0
    n = getattr(driver, "recent_n", None)  # the Trainer: a ring of len(recent), recent_n ever written
    return min(int(n), len(recent)) if n is not None else len(recent)


def field0_features(mapper) -> dict | None:
    feat = getattr(mapper, "last_features", None)
    if not feat:
        return None
    out = {}
    for k, v in feat.items():
        v = np.asarray(v)
        if v.ndim >= 1 and len(v):
            out[k] = v[0].item() if v.ndim == 1 else v[0].copy()
    return out


def take(session, version: int, run_state: str, steps_per_s: float, message: str | None = None,
         extra: dict | None = None) -> Snapshot:
    """Copy what the views need out of the session (worker thread only)."""
    d = session.driver
    t = session.trainer
    w = d.world
    r = d.runner
    cur = t.curriculum
    return Snapshot(
        version=version, run_state=run_state, settings=session.settings.model_dump(), driver=session.driver_name,
        tick=session.tick, steps=int(d.primitives), updates=int(d.updates), attempts=int(d.attempts),
        goals=int(d.goals), outs=int(d.outs), timeouts=int(d.timeouts), success_recent=d.success_recent(),
        steps_per_s=steps_per_s, learner=learner_summary(t), q=d.q.copy() if hasattr(d, "q") else t.q.copy(),
        start_mask=cur.start_mask, robot_xy=w.robot_xy[0].copy(), robot_theta=float(w.robot_theta[0]),
        ball_xy=w.ball_xy[0].copy(), state=int(r.state[0]), action=int(r.action[0]),
        attempt_primitives=int(r.attempt_primitives[0]), features=field0_features(r.mapper),
        trail=tuple(session.trail), metrics=t.metrics, metrics_n=len(t.metrics), message=message,
        learner_q=None if d is t or getattr(d, "q", None) is t.q else t.q.copy(), recent_n=recent_count(d),
        extra=dict(extra or {}), lesson=session.lesson, comparisons=comparison_views(session.comparisons),
    )


@dataclass(frozen=True)
class ComparisonView:
    """What a snapshot keeps of one comparison run (read by the servers)."""

    label: str
    note: str
    overrides: dict
    learner: dict
    config: dict                   # how it trains: mapper, noise, robot, actions (its table is judged so)
    q: np.ndarray = field(repr=False)
    metrics: list = field(repr=False)
    metrics_n: int = 0

    def summary(self) -> dict:
        return {"label": self.label, "note": self.note, "settings": self.overrides, "learner": self.learner}

    def metric_rows(self) -> list[dict]:
        return self.metrics[: self.metrics_n]


def comparison_views(runs) -> tuple[ComparisonView, ...]:
    out = []
    for r in runs:
        t = r.trainer
        lr = learner_summary(t)
        c = t.config
        config = {"mapper": c.mapper, "noise": c.noise, "robot": c.robot, "actions": c.actions}
        out.append(ComparisonView(r.label, r.note, dict(r.overrides), lr, config, t.q.copy(), t.metrics,
                                  len(t.metrics)))
    return tuple(out)
