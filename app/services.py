"""The long-lived parts of ``lemsoccer serve``, started and stopped together by the
FastAPI lifespan: the training worker thread and the viser dashboard.

``sys.setswitchinterval``: CPython hands the GIL to a waiting thread after this long
(5 ms by default). The training thread is CPU-bound and the server threads are
almost always idle, so a short interval lets a request in quickly without costing the
training anything measurable (benchmarks/bench_serve.py measures both).
"""
from __future__ import annotations

import sys
import threading

from core.params import Params

from .limits import SnapshotBell, StreamSlots
from .settings import ServeSettings, TrainSettings
from .worker import TrainingWorker


class Services:
    def __init__(self, settings: ServeSettings | None = None, train: TrainSettings | None = None,
                 params: Params | None = None, session=None):
        """``session``: one to continue (resumed from a checkpoint) instead of a new one."""
        self.settings = settings or ServeSettings()
        self.params = params or Params()
        s = self.settings
        checkpoints = None
        if s.run_dir and s.checkpoint_interval_s > 0:
            from .checkpoints import ServeCheckpoints

            checkpoints = ServeCheckpoints(s.run_dir, s.checkpoint_interval_s)
            if session is not None:
                checkpoints.adopt(session)
        self.checkpoints = checkpoints
        self.worker = TrainingWorker(train or TrainSettings(), self.params, snapshot_hz=s.snapshot_hz,
                                     watch_hz=s.watch_hz, step_budget_s=s.step_budget_s, session=session,
                                     checkpoints=checkpoints)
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
        for fn in self.on_start:
            fn(self)

    def stop(self) -> None:
        self.stopping.set()
        self.bell.ring()  # streams waiting for a snapshot end now
        if self.viser is not None:
            self.viser.stop()
            self.viser = None
        self.worker.stop_thread()
        if self._old_switch is not None:
            sys.setswitchinterval(self._old_switch)
            self._old_switch = None
