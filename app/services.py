"""The long-lived parts of ``lemsoccer serve``, started and stopped together by the
FastAPI lifespan: the training worker thread, the viser dashboard, the archive of saved
runs (app/checkpoints.py, ``RunArchive``) and the evaluation that runs beside the learner
(``EvaluationJob``, a thread of its own while it runs).

``sys.setswitchinterval``: CPython hands the GIL to a waiting thread after this long
(5 ms by default). The training thread is CPU-bound and the server threads are
almost always idle, so a short interval lets a request in quickly without costing the
training anything measurable (benchmarks/bench_serve.py measures both).
"""
from __future__ import annotations

import math
import sys
import threading
import time

from core.params import Params

from .limits import SnapshotBell, StreamSlots
from .settings import ServeSettings, TrainSettings
from .worker import Conflict, TrainingWorker


class Services:
    def __init__(self, settings: ServeSettings | None = None, train: TrainSettings | None = None,
                 params: Params | None = None, session=None):
        """``session``: one to continue (resumed from a checkpoint) instead of a new one."""
        self.settings = settings or ServeSettings()
        self.params = params or Params()
        s = self.settings
        from .checkpoints import RunArchive

        self.runs = RunArchive(s.run_dir)
        checkpoints = None
        if s.run_dir and s.checkpoint_interval_s > 0:
            from .checkpoints import ServeCheckpoints

            checkpoints = ServeCheckpoints(s.run_dir, s.checkpoint_interval_s)
            if session is not None:
                checkpoints.adopt(session)
        self.checkpoints = checkpoints
        self.worker = TrainingWorker(train or TrainSettings(), self.params, snapshot_hz=s.snapshot_hz,
                                     watch_hz=s.watch_hz, step_budget_s=s.step_budget_s, session=session,
                                     checkpoints=checkpoints, runs=self.runs)
        self.evaluation = EvaluationJob(self.worker, self.params)
        self.streams = StreamSlots(self.settings.max_streams)
        self.bell = SnapshotBell()  # rung with every snapshot: the event streams wait on it
        self.worker.on_snapshot(self.bell.ring)
        self.viser = None
        self.api_port: int | None = None  # set by the command once the socket is bound
        self._old_switch = None
        self.on_start: list = []  # called after start() (the command prints the URLs)
        self.stopping = threading.Event()  # set as soon as shutdown begins: long responses (SSE) end

    @property
    def viser_port(self) -> int | None:
        return None if self.viser is None else self.viser.port

    def start(self) -> None:
        """Start the worker and the viser server (raises PortInUse if its port is taken)."""
        self._old_switch = sys.getswitchinterval()
        sys.setswitchinterval(self.settings.switch_interval_s)
        if self.settings.viser and self.viser is None:
            from .viewer import ViserDashboard

            self.viser = ViserDashboard(self.worker, self.settings.host, self.settings.viser_port, self.params,
                                        controls=self.settings.show_viser_controls)
        self.worker.start_thread()
        if self.settings.autostart and self.worker.run_state == "idle":
            self.worker.submit("start")
        elif self.worker.run_state == "idle":
            self.worker.submit("note", waiting_note(self.worker.session))
        for fn in self.on_start:
            fn(self)

    def stop(self) -> None:
        self.stopping.set()
        self.bell.ring()  # streams waiting for a snapshot end now
        if self.viser is not None:
            self.viser.stop()
            self.viser = None
        self.worker.stop_thread()
        self.evaluation.join(5.0)
        if self._old_switch is not None:
            sys.setswitchinterval(self._old_switch)
            self._old_switch = None


def waiting_note(session) -> str:
    """What the status says while a serve waits for its first start."""
    t = session.trainer
    if t.primitives == 0:
        return "waiting at step 0: press start (lemsoccer serve --autostart starts at once)"
    cur = t.curriculum
    return (f"resumed at step {t.primitives:,} (stage {cur.stage}/{max(cur.m, 1)}, {t.updates:,} updates): "
            "press start to continue")


TRAIL_EVERY = 2
"chosen: a trajectory's points are every 2nd primitive (66 ms): smooth on the page, a tenth of the bytes."


def trail_json(trail: dict, outcome: int) -> dict:
    """One recorded attempt as the page draws it: robot and ball paths (m, 3 decimals) and how it ended."""
    from core.experiments.evaluate import TIMEOUT
    from core.sim.world import OUTCOME_NAMES

    def path(xy):
        pts = xy[::TRAIL_EVERY]
        if len(xy) and (len(xy) - 1) % TRAIL_EVERY:
            pts = list(pts) + [xy[-1]]
        return [[round(float(x), 3), round(float(y), 3)] for x, y in pts]

    name = "timeout" if outcome == TIMEOUT else OUTCOME_NAMES[outcome]
    return {"robot": path(trail["robot"]), "ball": path(trail["ball"]), "outcome": name}


EVAL_HISTORY = 20
"chosen: finished evaluations kept for the page's table."


def _clean(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


class EvaluationJob:
    """One evaluation at a time (core.experiments.evaluate.evaluate, Table 2's protocol) in a
    thread of its own, beside the learner: the current greedy Q-table (a copy, taken when
    asked) or a baseline controller on ``episodes`` seeded starts. The servers read
    ``state()``; nothing here touches the live trainer."""

    def __init__(self, worker, params: Params):
        self.worker = worker
        self.params = params
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self.status = "idle"  # idle | running | done | failed
        self.request: dict | None = None
        self.result: dict | None = None
        self.error: str | None = None
        self.started: float | None = None
        self.finished: float | None = None
        self.history: list[dict] = []

    def start(self, controller: str, episodes: int, seed: int = 0, starts: str = "paper", table: str = "learner",
              robot: str | None = None, trajectories: int = 0, label: str | None = None) -> dict:
        """Begin an evaluation; Conflict if one is running, ValueError if the controller cannot be built.
        ``table``: whose Q-table ``learned`` follows, the learner's or a lesson comparison run's
        (by its label); ``robot``: a robot preset (None: the run's); ``trajectories``: the first
        attempts whose paths come back with the result (for the lesson panel's top view)."""
        from core.experiments.controllers import make_controller

        snap = self.worker.snapshot
        settings = snap.settings
        if table == "learner":
            q = snap.learner_table.copy()
            how = settings
        else:
            found = snap.comparison(table)
            if found is None:
                names = ", ".join(["learner"] + [c.label for c in snap.comparisons])
                raise ValueError(f"no table {table!r}: the tables are {names}")
            if controller != "learned":
                raise ValueError("a comparison run's table is evaluated with controller 'learned'")
            q, how = found.q.copy(), found.config  # judged as it was trained
        ctrl = make_controller(controller, self.params, qtable=q if controller == "learned" else None)
        request = {"controller": controller, "episodes": int(episodes), "seed": int(seed), "starts": starts,
                   "mapper": how["mapper"], "noise": how["noise"], "robot": robot or how["robot"],
                   "actions": how["actions"], "table": table, "label": label or controller,
                   "trajectories": int(trajectories),
                   "at_steps": snap.learner["steps"], "at_updates": snap.learner["updates"],
                   "stage": snap.learner["stage"], "stages": snap.learner["stages"],
                   "curriculum": settings["curriculum"]}
        with self._lock:
            if self.status == "running":
                raise Conflict("an evaluation is running already: wait for its result (GET /api/evaluate)")
            self.status, self.request, self.result, self.error = "running", request, None, None
            self.started, self.finished = time.time(), None
            self._thread = threading.Thread(target=self._run, args=(ctrl, request), name="lemsoccer-evaluate",
                                            daemon=True)
            self._thread.start()
        return self.state()

    def _run(self, ctrl, request: dict) -> None:
        from core.experiments.evaluate import evaluate

        try:
            k = min(request["trajectories"], request["episodes"])
            res = evaluate(ctrl, episodes=request["episodes"], seed=request["seed"], starts=request["starts"],
                           mapper=request["mapper"], noise=request["noise"], robot=request["robot"],
                           actions=request["actions"], params=self.params, record=range(k))
            summary = {key: _clean(v) for key, v in res.summary().items()}
            summary.update({key: request[key] for key in ("at_steps", "at_updates", "stage", "stages", "curriculum",
                                                          "table", "label", "robot")})
            summary["trails"] = [trail_json(res.trails[i], int(res.outcome[i])) for i in range(k)]
            with self._lock:
                self.result, self.status = summary, "done"
                self.history = (self.history + [summary])[-EVAL_HISTORY:]
        except Exception as exc:  # a bug or a missing module: reported, the server goes on
            with self._lock:
                self.error, self.status = f"{type(exc).__name__}: {exc}", "failed"
        finally:
            self.finished = time.time()

    def state(self) -> dict:
        with self._lock:
            elapsed = None if self.started is None else (self.finished or time.time()) - self.started
            return {"state": self.status, "request": self.request, "result": self.result, "error": self.error,
                    "seconds": None if elapsed is None else round(elapsed, 2), "history": list(self.history)}

    def join(self, timeout: float | None = None) -> None:
        t = self._thread
        if t is not None:
            t.join(timeout)
