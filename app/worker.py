"""The background worker: one thread that owns the training session and runs it.

Core has no threads; this is where they live. The servers never touch the session:
they send commands (start, pause, resume, step, reset, settings, Q-table upload),
which the worker runs between two primitives, and they read the latest
``Snapshot`` (app/snapshot.py), which the worker publishes

* in watch mode after every primitive, paced at ``watch_hz`` (30 Hz: one 33 ms frame
  of the paper per real 33 ms);
* in fast mode ``snapshot_hz`` times a second, training flat out in between (the
  loop does nothing but ``step()`` and a check for waiting commands, so it keeps the
  throughput of the headless ``lemsoccer train``).

Run states: ``idle`` (built, never started, or just reset), ``running``, ``paused``.
A step is allowed when not running and leaves the worker paused.
"""
from __future__ import annotations

import threading
import time
from collections import deque
from concurrent.futures import Future

import numpy as np
from pydantic import ValidationError

from . import snapshot as snap
from .session import EXPERIMENT, STEP_UNITS, NeedsWatchMode, Session
from .settings import WATCH_HZ_RANGE, TrainSettings


class Refused(Exception):
    """A command the worker cannot carry out in its current state, or a bad setting;
    the message says why. Nothing was changed."""


class Conflict(Refused):
    """The command does not fit the run state (e.g. step while running)."""


class Busy(Refused):
    """Too many commands are waiting already (the worker is in a long one)."""


MAX_PENDING_COMMANDS = 32
"chosen: commands queued at once; more are refused, so a flood of requests cannot grow the queue."


class TrainingWorker:
    def __init__(self, settings: TrainSettings | None = None, params=None, snapshot_hz: float = 5.0,
                 watch_hz: float = 30.0, step_budget_s: float | None = 10.0, session: Session | None = None,
                 checkpoints=None, runs=None):
        """``session``: one to drive (a resumed one) instead of a new one from ``settings``;
        ``checkpoints``: an app.checkpoints.ServeCheckpoints to save to; ``runs``: an
        app.checkpoints.RunArchive that keeps each run a reset, a new experiment or an
        upload replaces (None: one in memory)."""
        from .checkpoints import RunArchive

        self.session = session if session is not None else Session(settings or TrainSettings(), params)
        self.checkpoints = checkpoints
        self.runs = runs if runs is not None else RunArchive(None)
        self.watch_hz = watch_hz
        self.checkpoint_error: str | None = None
        self.snapshot_period = 1.0 / snapshot_hz
        self.watch_period = 1.0 / watch_hz
        self.step_budget_s = step_budget_s
        self.run_state = "idle"
        self._commands: deque = deque()
        self._wake = threading.Event()
        self._stop = False
        self._thread: threading.Thread | None = None
        self._version = 0
        self._rate_mark = (time.perf_counter(), 0)
        self._next_frame = time.perf_counter()
        self._steps_per_s = 0.0
        self._message: str | None = None
        self.snapshot: snap.Snapshot = snap.take(self.session, 0, self.run_state, 0.0, extra=self._extra())
        self._listeners: list = []  # called with each new snapshot (worker thread; keep them tiny)

    # ------------------------------------------------------------ lifecycle
    def start_thread(self) -> "TrainingWorker":
        if self._thread is None:
            self._thread = threading.Thread(target=self._loop, name="lemsoccer-worker", daemon=True)
            self._thread.start()
        return self

    def stop_thread(self, timeout: float = 5.0) -> None:
        self._stop = True
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def on_snapshot(self, fn) -> None:
        self._listeners.append(fn)

    # ------------------------------------------------------------- commands
    def submit(self, name: str, *args) -> Future:
        """Queue a command; the future resolves to the snapshot after it (or raises Refused)."""
        fut: Future = Future()
        if not self.alive:
            self._run_command(name, args, fut)  # no thread (tests): run it here
        elif len(self._commands) >= MAX_PENDING_COMMANDS:
            fut.set_exception(Busy(f"{MAX_PENDING_COMMANDS} commands are waiting already; try again shortly"))
        else:
            self._commands.append((name, args, fut))
            self._wake.set()
        return fut

    def call(self, name: str, *args, timeout: float = 60.0) -> snap.Snapshot:
        return self.submit(name, *args).result(timeout)

    def _drain(self) -> None:
        while self._commands:
            name, args, fut = self._commands.popleft()
            self._run_command(name, args, fut)

    def _run_command(self, name, args, fut: Future) -> None:
        if not fut.set_running_or_notify_cancel():
            return
        try:
            getattr(self, f"_cmd_{name}")(*args)
        except Refused as exc:
            fut.set_exception(exc)
            return
        except Exception as exc:  # a bug or a missing module: report it, keep serving
            fut.set_exception(Refused(f"{name} failed: {type(exc).__name__}: {exc}"))
            return
        fut.set_result(self._publish())

    def _cmd_start(self) -> None:
        if self.run_state == "running":
            raise Conflict("already running")
        self._set_running()

    def _cmd_resume(self) -> None:
        if self.run_state == "running":
            raise Conflict("already running")
        if self.run_state == "idle":
            raise Conflict("not started yet: use start")
        self._set_running()

    def _cmd_pause(self) -> None:
        if self.run_state != "running":
            raise Conflict(f"not running (state is {self.run_state})")
        self.run_state = "paused"

    def _cmd_step(self, unit: str = "primitive") -> None:
        if unit not in STEP_UNITS:
            raise Refused(f"unit must be one of {', '.join(STEP_UNITS)}")
        if self.run_state == "running":
            raise Conflict("pause before stepping")
        taken, ended = self.session.step_unit(unit, budget_s=self.step_budget_s)
        self.run_state = "paused"
        if not ended:
            self._message = (f"step stopped after {taken:,} time steps ({self.step_budget_s:g} s): "
                             f"field 0's {unit} has not ended yet")

    def _cmd_reset(self) -> None:
        kept, _ = self._keep_all("reset")
        self.session.reset()
        self.run_state = "idle"
        self._rate_mark = (time.perf_counter(), 0)
        self._message = "reset: a new experiment at step 0" + _kept_note(kept)

    def _cmd_replay(self) -> None:
        try:
            self.session.replay()
        except ValueError as exc:
            raise Refused(str(exc)) from None

    def _cmd_settings(self, changes: dict) -> None:
        try:
            new = self.session.settings.merged(changes)
        except ValidationError as exc:
            raise Refused(validation_reason(exc)) from None
        old = self.session.settings
        new_experiment = [k for k in EXPERIMENT if getattr(old, k) != getattr(new, k)]
        kept, kept_runs = self._keep_all("changed " + ", ".join(new_experiment)) if new_experiment else (None, [])
        try:
            changed = self.session.apply(new)
        except (ValueError, ImportError) as exc:
            self._forget(kept, kept_runs)  # the runs they hold are still the current ones
            raise Refused(str(exc)) from None
        if changed:
            self._rate_mark = (time.perf_counter(), self.session.driver.primitives)
            self._message = ("changed " + ", ".join(changed) + (": a new experiment at step 0" if new_experiment else "")
                             + _kept_note(kept))

    def _cmd_lesson(self, lesson) -> None:
        """Load a lesson (app/lessons.py): the run and its comparison runs are saved first."""
        kept, kept_runs = self._keep_all(f"lesson {lesson.id} started")
        try:
            self.session.start_lesson(lesson)
        except (ValueError, ImportError) as exc:
            self._forget(kept, kept_runs)
            raise Refused(str(exc)) from None
        self.run_state = "idle"
        self._rate_mark = (time.perf_counter(), 0)
        extra = f" and {len(lesson.comparisons)} comparison run(s) beside it" if lesson.comparisons else ""
        self._message = (f"lesson {lesson.id}: {lesson.title}: its settings are loaded{extra}; press start"
                         + _kept_note(kept))

    def _cmd_end_lesson(self) -> None:
        if self.session.lesson is None:
            raise Conflict("no lesson is in progress")
        lesson = self.session.lesson
        kept = self._keep_comparisons(f"lesson {lesson.id} ended")
        self.session.end_lesson()
        self._message = f"lesson {lesson.id} ended; the run goes on" + (
            f"; its {len(kept)} comparison run(s) are saved (Saved runs)" if kept else "")

    def _cmd_place(self, robot, ball) -> None:
        try:
            self.session.place(robot, ball)
        except NeedsWatchMode as exc:
            raise Conflict(str(exc)) from None
        except ValueError as exc:
            raise Refused(str(exc)) from None
        self._message = None

    def _keep_all(self, reason: str) -> tuple[dict | None, list[dict]]:
        """Save the learner's run and the lesson's comparison runs before something replaces them;
        if one cannot be saved, none is kept and the command is refused (nothing changes)."""
        kept = self._keep_run(reason)
        try:
            return kept, self._keep_comparisons(reason)
        except Refused:
            self._forget(kept, [])
            raise

    def _forget(self, kept: dict | None, kept_runs: list[dict]) -> None:
        """Take back saved copies of runs that stay current after all (the command failed)."""
        for k in [kept, *kept_runs]:
            if k is not None:
                self.runs.discard(k["id"])

    def _keep_comparisons(self, reason: str) -> list[dict]:
        """Save the lesson's comparison runs before they are replaced (those worth keeping)."""
        kept = []
        base = self.session.settings.model_dump()
        for c in self.session.comparisons:
            try:
                saved = self._save(c.trainer, c.settings(base), f"{reason} ({c.describe()})", f"comparison run {c.label}")
            except Refused:
                self._forget(None, kept)
                raise
            if saved is not None:
                kept.append(saved)
        return kept

    def _cmd_qtable(self, q: np.ndarray) -> None:
        kept = self._keep_run("Q-table uploaded")
        self.session.load_qtable(q)
        self._message = "Q-table uploaded: it is the learner's table now" + _kept_note(kept)

    def _cmd_note(self, text: str) -> None:
        self._message = text

    def _cmd_pace(self, watch_hz: float) -> None:
        lo, hi = WATCH_HZ_RANGE
        if not lo <= watch_hz <= hi:
            raise Refused(f"watch_hz must be in [{lo:g}, {hi:g}]")
        self.watch_hz = float(watch_hz)
        self.watch_period = 1.0 / self.watch_hz
        self._message = f"watch mode: {self.watch_hz:g} primitives a second ({self.watch_hz / 30:.2g}x real time)"

    def _keep_run(self, reason: str) -> dict | None:
        """Save the learner's run before something replaces it (None: nothing to keep). A
        failure to save refuses the command: nothing is lost and nothing changes."""
        return self._save(self.session.trainer, self.session.settings.model_dump(), reason, "the current run")

    def _save(self, trainer, settings: dict, reason: str, what: str) -> dict | None:
        """Keep one trainer's run in the saved runs (None: nothing worth keeping); Refused naming
        ``what`` if it cannot be written."""
        if not self.runs.worth_keeping(trainer):
            return None
        try:
            return self.runs.save(trainer, settings, reason)
        except OSError as exc:
            raise Refused(f"could not save {what} first ({type(exc).__name__}: {exc}); nothing changed") from None

    def _extra(self) -> dict:
        return {"watch_hz": self.watch_hz}

    def _set_running(self) -> None:
        self.run_state = "running"
        self._rate_mark = (time.perf_counter(), self.session.driver.primitives)
        self._next_frame = time.perf_counter()

    # ----------------------------------------------------------------- loop
    def _loop(self) -> None:
        while not self._stop:
            self._wake.clear()
            self._drain()
            self._maybe_checkpoint()
            if self.run_state != "running":
                self._wake.wait(0.25)
            elif self.session.settings.mode == "fast":
                self._run_fast()
            else:
                self._run_watch()
        self._drain()
        self._maybe_checkpoint(final=True)
        if self.session.comparisons:  # a checkpoint holds the learner only: keep the comparison runs too
            try:
                self._keep_comparisons("server stopped")
            except Refused as exc:
                print(f"lemsoccer serve: {exc}", flush=True)

    def _maybe_checkpoint(self, final: bool = False) -> None:
        """Save a checkpoint if one is due (or on the way out, if anything changed). A
        failure (disk full, no permission) is reported in the status and tried again at
        the next interval; training goes on."""
        ck = self.checkpoints
        if ck is None or not (ck.due(self.session) or final and ck.key(self.session) != ck.last_key):
            return
        try:
            path = ck.save(self.session)
        except (OSError, ValueError) as exc:
            ck.saved_at = time.monotonic()  # not again before the next interval
            self.checkpoint_error = f"checkpoint failed: {type(exc).__name__}: {exc}"
            self._message = self.checkpoint_error
            print(f"lemsoccer serve: {self.checkpoint_error}", flush=True)
            return
        if self.checkpoint_error is not None:
            self.checkpoint_error = None
            self._message = f"checkpoint written again: {path}"
    def _run_fast(self) -> None:
        """Train flat out for one snapshot period or until a command waits."""
        deadline = time.perf_counter() + self.snapshot_period
        step = self.session.step
        clock = time.perf_counter
        commands = self._commands
        while not commands and not self._stop:
            step()
            if clock() >= deadline:
                break
        self._publish()

    def _run_watch(self) -> None:
        """One primitive per frame, in real time."""
        self.session.step()
        self._publish()
        self._next_frame += self.watch_period
        now = time.perf_counter()
        if self._next_frame < now - 0.25:  # fell behind (e.g. a slow command): do not rush to catch up
            self._next_frame = now
        wait = self._next_frame - now
        if wait > 0:
            self._wake.wait(wait)

    def _publish(self) -> snap.Snapshot:
        now = time.perf_counter()
        prims = self.session.driver.primitives
        t0, p0 = self._rate_mark
        if self.run_state == "running" and now - t0 >= 0.5:
            self._steps_per_s = (prims - p0) / (now - t0)
            self._rate_mark = (now, prims)
        elif self.run_state != "running":
            self._steps_per_s = 0.0
        self._version += 1
        s = snap.take(self.session, self._version, self.run_state, self._steps_per_s, self._message, extra=self._extra())
        self.snapshot = s
        for fn in self._listeners:
            fn(s)
        return s


def _kept_note(kept: dict | None) -> str:
    if kept is None:
        return ""
    return (f"; the run before ({kept['steps']:,} steps, stage {kept['stage']}/{max(kept['stages'], 1)}) is saved as "
            f"{kept['id']} (Saved runs, GET /api/runs)")


def validation_reason(exc: ValidationError) -> str:
    parts = []
    for e in exc.errors():
        loc = ".".join(str(x) for x in e.get("loc", ())) or "settings"
        parts.append(f"{loc}: {e.get('msg')}")
    return "; ".join(parts)
