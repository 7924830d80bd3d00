"""The viser server with the field scene and the GUI panel, fed from worker snapshots.

viser runs its own web server (it cannot be mounted in FastAPI): the dashboard page
embeds it in an iframe. A busy port would make viser silently take the next one, so
the port is checked before and after start, and a move is an error.

One updater thread pushes snapshots to the connected clients: every snapshot in watch
mode (30 Hz), which is also every snapshot in fast mode (a few a second); the heatmap
and the charts at most twice and once a second. With no client connected it does
nothing, so it costs the training nothing.
"""
from __future__ import annotations

import threading
import time

import viser

from core.params import Params

from . import views
from .gui import DashboardGui
from .ports import PortInUse, ensure_free
from .scene import FieldScene

HEATMAP_PERIOD = 0.5
CURVES_PERIOD = 1.0
MIN_FRAME_PERIOD = 1.0 / 30.0


class ViserDashboard:
    def __init__(self, worker, host: str = "127.0.0.1", port: int = 8080, params: Params | None = None,
                 controls: bool = True):
        self.worker = worker
        self.params = params or worker.session.params
        ensure_free(host, port, "viser port")
        self.server = viser.ViserServer(host=host, port=port, label="LEM soccer (Asada et al. 1996)", verbose=False)
        actual = self.server.get_port()
        if port != 0 and actual != port:
            self.server.stop()
            raise PortInUse(f"viser port {host}:{port} is not available (viser moved to {actual}); "
                            "choose another with --viser-port")
        self.port = actual
        self.host = host
        self.scene = FieldScene(self.server, self.params)
        self.gui = DashboardGui(self.server, worker, self.params, controls=controls, scene=self.scene)
        self._new = threading.Event()
        self._force = threading.Event()
        self._stop = False
        self.frames = 0
        worker.on_snapshot(lambda _snap: self._new.set())
        self.server.on_client_connect(lambda _client: (self._force.set(), self._new.set()))
        self._thread = threading.Thread(target=self._loop, name="lemsoccer-viser", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop = True
        self._new.set()
        self._thread.join(5.0)
        self.server.stop()

    def _loop(self) -> None:
        last_version = -1
        last_frame = last_heatmap = last_curves = 0.0
        while not self._stop:
            self._new.wait(0.5)
            self._new.clear()
            if self._stop:
                break
            if not self.server.get_clients():
                continue
            snap = self.worker.snapshot
            force = self._force.is_set()
            if snap.version == last_version and not force:
                continue
            now = time.perf_counter()
            if now - last_frame < MIN_FRAME_PERIOD and not force:
                self._new.set()  # come back for it
                time.sleep(MIN_FRAME_PERIOD - (now - last_frame))
                continue
            self._force.clear()
            try:
                self._push(snap, force or now - last_heatmap >= HEATMAP_PERIOD,
                           force or now - last_curves >= CURVES_PERIOD)
            except Exception as exc:  # a client vanishing mid-update must not kill the updater
                print(f"lemsoccer serve: viser update failed: {type(exc).__name__}: {exc}")
                time.sleep(0.5)
                continue
            last_version, last_frame = snap.version, now
            if force or now - last_heatmap >= HEATMAP_PERIOD:
                last_heatmap = now
            if force or now - last_curves >= CURVES_PERIOD:
                last_curves = now

    def _push(self, snap, heatmap: bool, curves: bool) -> None:
        image = views.camera_image(snap.robot_xy, snap.robot_theta, snap.ball_xy, self.params)
        view = views.camera_view(snap, self.params, image=image)
        with self.server.atomic():
            self.scene.update(snap, image)
            self.gui.update_fast(snap, view)
            if heatmap:
                self.gui.update_heatmap(snap)
            if curves:
                self.gui.update_curves(snap)
        self.frames += 1
