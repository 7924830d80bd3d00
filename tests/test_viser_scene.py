"""The viser scene and GUI on port 0: the field's elements exist, an update moves robot,
ball, trail and images to the snapshot, a connected websocket client receives live
updates, GUI controls reach the worker, and a busy port is an error, not a move."""
from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest

from app.ports import PortInUse
from app.settings import TrainSettings
from app.viewer import ViserDashboard
from app.worker import TrainingWorker
from core.spaces import states as S

SCENE_NODES = ("/field/floor", "/field/lines", "/field/goal", "/ball", "/robot", "/robot/body", "/robot/camera",
               "/trail", "/robot/label")


@pytest.fixture
def worker():
    w = TrainingWorker(TrainSettings(fields=8, mode="watch", dt=100), watch_hz=120.0).start_thread()
    yield w
    w.stop_thread()


@pytest.fixture
def dash(worker):
    d = ViserDashboard(worker, "127.0.0.1", 0)
    yield d
    d.stop()


class FakeEvent:
    client = None
    target = None


def test_scene_has_the_field(dash):
    assert dash.port > 0
    nodes = dash.server.scene._handle_from_node_name
    for name in SCENE_NODES:
        assert name in nodes, name


def test_update_follows_the_snapshot(worker, dash):
    for _ in range(40):
        snap = worker.call("step", "primitive")
    dash._push(snap, heatmap=True, curves=True)
    scene, gui = dash.scene, dash.gui
    np.testing.assert_allclose(scene.robot.position[:2], snap.robot_xy, atol=1e-6)
    np.testing.assert_allclose(scene.ball.position[:2], snap.ball_xy, atol=1e-6)
    assert scene.trail.points.shape[1:] == (2, 3) and len(scene.trail.points) == len(snap.trail) - 1
    np.testing.assert_allclose(scene.trail.points[-1, 1, :2], snap.trail[-1], atol=1e-5)
    assert scene.frustum.image.shape == (60, 80, 3)
    assert scene.label.text == S.LABELS[snap.state]
    assert gui.camera.image.shape[0] > 200  # the enlarged, annotated view
    assert S.LABELS[snap.state] in gui.state_label.value
    assert gui.q_bars.image.ndim == 3 and gui.heatmap.image.ndim == 3
    assert "tick" in gui.status.content


def test_heatmap_selector_shows_one_action(worker, dash):
    q = np.zeros((S.N_STATES, 9))
    q[5, 2] = 1.0
    worker.call("qtable", q)
    gui = dash.gui
    gui.heatmap_choice.value = "max"  # setting a value fires its callback
    full = gui.heatmap.image.copy()
    gui.heatmap_choice.value = "FF"
    assert gui.heatmap_action == 0
    assert not np.array_equal(full, gui.heatmap.image)  # Q(s, FF) is zero everywhere


def test_gui_controls_reach_the_worker(worker, dash):
    gui = dash.gui
    gui.inputs["alpha"].value = 0.2  # editing an input alone applies nothing
    time.sleep(0.1)
    assert worker.snapshot.settings["alpha"] == pytest.approx(0.05)
    gui._on_apply(FakeEvent())
    deadline = time.time() + 5
    while worker.snapshot.settings["alpha"] != pytest.approx(0.2) and time.time() < deadline:
        time.sleep(0.02)
    assert worker.snapshot.settings["alpha"] == pytest.approx(0.2)
    gui._send(FakeEvent(), "step", "action")
    deadline = time.time() + 5
    while worker.snapshot.tick == 0 and time.time() < deadline:
        time.sleep(0.02)
    assert worker.snapshot.tick > 0 and worker.snapshot.run_state == "paused"


def camera_hello() -> bytes:
    """What a browser sends first: its camera pose (viser counts a client as connected
    after its first camera message)."""
    import msgspec
    from viser import _messages

    msg = _messages.ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, -3.0, 3.0), fov=1.0, near=0.01,
                                        far=100.0, image_height=480, image_width=640, look_at=(0.0, 0.0, 0.0),
                                        up_direction=(0.0, 0.0, 1.0))
    return msgspec.msgpack.encode(msg.as_serializable_dict())


def test_connected_client_gets_live_frames(worker, dash):
    import viser
    from websockets.sync.client import connect

    received = []
    stop = threading.Event()

    def listen():
        with connect(f"ws://127.0.0.1:{dash.port}", subprotocols=[f"viser-v{viser.__version__}"],
                     max_size=None) as ws:
            ws.send(camera_hello())
            while not stop.is_set():
                try:
                    received.append(len(ws.recv(timeout=0.2)))
                except TimeoutError:
                    pass

    t = threading.Thread(target=listen, daemon=True)
    t.start()
    deadline = time.time() + 10
    while not dash.server.get_clients() and time.time() < deadline:
        time.sleep(0.05)
    worker.call("start")
    time.sleep(1.5)
    worker.call("pause")
    stop.set()
    t.join(3)
    assert dash.frames >= 10  # watch mode: a frame per primitive (at most 30 Hz)
    assert len(received) > 10


def test_busy_port_is_an_error(worker):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        with pytest.raises(PortInUse, match="viser port"):
            ViserDashboard(worker, "127.0.0.1", port)
