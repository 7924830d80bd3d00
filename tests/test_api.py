"""The FastAPI app with TestClient: status, control, settings, Q-table files, metrics,
camera, event stream, docs, dashboard page. The services are a small set-up (16 fields,
no viser, not started); ``dependency_overrides`` swaps in another worker."""
from __future__ import annotations

import io
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.api import create_app
from app.api.dependencies import get_worker
from app.services import Services
from app.settings import ServeSettings, TrainSettings
from core.files.qtable import load_qtable_bytes, qtable_npz_bytes
from core.spaces import states as S


@pytest.fixture
def services():
    return Services(ServeSettings(viser=False, autostart=False, snapshot_hz=20.0),
                    TrainSettings(fields=16, dt=200))


@pytest.fixture
def app(services):
    return create_app(services=services)


@pytest.fixture
def client(app):
    with TestClient(app) as c:  # runs the lifespan: the worker thread starts and stops with it
        yield c


def status(client) -> dict:
    r = client.get("/api/status")
    assert r.status_code == 200
    return r.json()


def test_dependency_override_swaps_the_worker(app, client):
    from app.worker import TrainingWorker

    other = TrainingWorker(TrainSettings(fields=3, mode="watch", seed=9))
    app.dependency_overrides[get_worker] = lambda: other
    try:
        assert client.get("/api/settings").json()["seed"] == 9
        assert client.post("/api/control/step").json()["steps"] == 1  # no thread: runs in the caller
    finally:
        app.dependency_overrides.clear()
    assert client.get("/api/settings").json()["seed"] == 0


def test_status_fields(client):
    s = status(client)
    assert s["run_state"] == "idle" and s["mode"] == "fast" and s["driver"] == "learner"
    f0 = s["field0"]
    assert 0 <= f0["state"] < S.N_STATES and f0["state_label"] == S.LABELS[f0["state"]]
    assert len(f0["q"]) == 9 and f0["action_label"] is not None
    assert s["learner"]["stage"] == 1 and s["learner"]["stages"] == 3
    cfg = client.get("/api/config").json()
    assert cfg["viser_port"] is None and cfg["viser_url"] is None and cfg["snapshot_hz"] == 20.0


def test_step_units_and_run_states(client):
    s0 = status(client)
    s1 = client.post("/api/control/step").json()
    assert s1["tick"] == s0["tick"] + 1 and s1["steps"] == s0["steps"] + 16 and s1["run_state"] == "paused"
    s2 = client.post("/api/control/step", params={"unit": "action"}).json()
    assert s2["tick"] > s1["tick"]
    s3 = client.post("/api/control/step", params={"unit": "attempt"}).json()
    assert s3["attempts"] > s2["attempts"]
    assert client.post("/api/control/step", params={"unit": "leap"}).status_code == 422
    assert client.post("/api/control/pause").status_code == 409  # not running
    assert client.post("/api/control/resume").json()["run_state"] == "running"
    assert client.post("/api/control/step").status_code == 409  # pause first
    assert client.post("/api/control/start").status_code == 409
    time.sleep(0.2)
    p = client.post("/api/control/pause").json()
    assert p["run_state"] == "paused" and p["tick"] > s3["tick"]
    r = client.post("/api/control/reset").json()
    assert r["run_state"] == "idle" and r["tick"] == 0 and r["steps"] == 0
    assert client.post("/api/control/resume").status_code == 409  # idle: use start
    assert client.post("/api/control/start").json()["run_state"] == "running"


def test_settings_valid_and_refused(client):
    before = client.get("/api/settings").json()
    assert before["alpha"] == pytest.approx(0.05) and before["fields"] == 16
    r = client.put("/api/settings", json={"alpha": 0.1, "dt": 500})
    assert r.status_code == 200 and r.json()["alpha"] == 0.1 and r.json()["dt"] == 500
    for bad in ({"alpha": 2.0}, {"gamma": 1.0}, {"dt": 0}, {"fields": 0}, {"curriculum": "hard-first"},
                {"mapper": "sonar"}, {"mode": "slow"}, {"warp": 9}, {"seed": -1}):
        r = client.put("/api/settings", json=bad)
        assert r.status_code == 422, bad
        assert r.json()["detail"]
    r = client.put("/api/settings", json={"mode": "watch", "policy": "uploaded"})
    assert r.status_code == 400 and "upload" in r.json()["detail"]
    after = client.get("/api/settings").json()
    assert after == {**before, "alpha": 0.1, "dt": 500}


def test_layout_change_keeps_learning_experiment_change_resets(client):
    client.post("/api/control/step", params={"unit": "attempt"})
    for _ in range(30):
        client.post("/api/control/step", params={"unit": "attempt"})
    q = load_qtable_bytes(client.get("/api/qtable.npz").content)
    steps = status(client)["steps"]
    s = client.put("/api/settings", json={"mode": "watch"})
    assert s.status_code == 200
    st = status(client)
    assert st["learner"]["fields"] == 1 and st["learner"]["steps"] == steps
    np.testing.assert_array_equal(load_qtable_bytes(client.get("/api/qtable.npz").content), q)
    client.put("/api/settings", json={"seed": 5})
    assert status(client)["learner"]["steps"] == 0
    assert not load_qtable_bytes(client.get("/api/qtable.npz").content).any()


def test_watch_policies_run(client):
    assert client.put("/api/settings", json={"mode": "watch", "policy": "fuzzy"}).status_code == 200
    s = client.post("/api/control/step", params={"unit": "action"}).json()
    assert s["driver"] == "fuzzy" and s["tick"] >= 1
    assert client.post("/api/control/replay").json()["field0"]["attempt_primitives"] == 0
    assert client.put("/api/settings", json={"policy": "servo2"}).json()["policy"] == "servo2"
    assert client.post("/api/control/step").json()["driver"] == "servo2"
    assert client.put("/api/settings", json={"policy": "learn"}).status_code == 200
    assert client.post("/api/control/replay").status_code == 400  # nothing to replay while learning


def test_qtable_files_and_upload(client):
    r = client.get("/api/qtable.npz")
    assert r.status_code == 200 and r.headers["content-type"] == "application/octet-stream"
    with np.load(io.BytesIO(r.content), allow_pickle=False) as z:
        assert z["q"].shape == (S.N_STATES, 9) and list(z["labels"]) == list(S.LABELS)
    csv_lines = client.get("/api/qtable.csv").text.strip().splitlines()
    assert len(csv_lines) == S.N_STATES + 1 and csv_lines[0].startswith("state,label,FF")
    assert np.array(client.get("/api/qtable.json").json()["q"]).shape == (S.N_STATES, 9)

    q = np.random.default_rng(1).random((S.N_STATES, 9))
    r = client.put("/api/qtable", content=qtable_npz_bytes(q), headers={"content-type": "application/octet-stream"})
    assert r.status_code == 200, r.text
    np.testing.assert_allclose(load_qtable_bytes(client.get("/api/qtable.npz").content), q)
    q2 = q * 0.5
    r = client.put("/api/qtable", files={"file": ("q.npz", qtable_npz_bytes(q2), "application/octet-stream")})
    assert r.status_code == 200
    np.testing.assert_allclose(load_qtable_bytes(client.get("/api/qtable.npz").content), q2)
    assert client.put("/api/settings", json={"mode": "watch", "policy": "uploaded"}).status_code == 200
    assert client.post("/api/control/step").json()["driver"] == "uploaded"


@pytest.mark.parametrize("payload, code, words", [
    (b"not a zip at all", 400, "npz"),
    (qtable_npz_bytes(np.zeros((S.N_STATES, 9)))[:100], 400, "npz"),
    (b"x" * 1_000_001, 413, "larger"),
])
def test_bad_upload_is_refused_and_table_unchanged(client, payload, code, words):
    before = client.get("/api/qtable.npz").content
    r = client.put("/api/qtable", content=payload, headers={"content-type": "application/octet-stream"})
    assert r.status_code == code and words in r.json()["detail"]
    np.testing.assert_array_equal(load_qtable_bytes(client.get("/api/qtable.npz").content),
                                  load_qtable_bytes(before))


def test_bad_shape_upload(client):
    buf = io.BytesIO()
    np.savez(buf, q=np.zeros((10, 9)))
    r = client.put("/api/qtable", content=buf.getvalue())
    assert r.status_code == 400 and "shape" in r.json()["detail"]


def test_metrics_json_and_csv(client):
    for _ in range(15):
        client.post("/api/control/step", params={"unit": "attempt"})
    m = client.get("/api/metrics").json()
    assert m["count"] >= 2 and m["columns"][0] == "step"
    assert {"step", "sum_max_q", "delta_q", "epsilon", "stage"} <= set(m["metrics"][0])
    assert m["metrics"][0]["delta_q"] is None  # first check only records: NaN becomes null
    thin = client.get("/api/metrics", params={"max_points": 2}).json()
    assert thin["count"] <= 2 + len(thin["shifts"])
    csv_text = client.get("/api/metrics", params={"format": "csv"}).text.splitlines()
    assert csv_text[0].startswith("step,updates,stage,sum_max_q") and len(csv_text) == m["count"] + 1


def test_camera_png(client):
    import cv2

    r = client.get("/api/camera.png")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    img = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape[0] >= 60 and img.shape[1] >= 80
    raw = cv2.imdecode(np.frombuffer(client.get("/api/camera.png", params={"annotated": False}).content, np.uint8),
                       cv2.IMREAD_COLOR)
    assert raw.shape == (60, 80, 3)


def test_event_stream(client):
    client.post("/api/control/start")
    with client.stream("GET", "/api/stream", params={"limit": 3, "interval": 0.05}) as r:
        assert r.headers["content-type"].startswith("text/event-stream")
        events = [line for line in r.iter_lines() if line.startswith("data: ")]
    assert len(events) == 3


def test_docs_openapi_and_page(client):
    assert client.get("/docs").status_code == 200
    paths = client.get("/openapi.json").json()["paths"]
    for p in ("/api/status", "/api/control/step", "/api/settings", "/api/qtable.npz", "/api/qtable", "/api/metrics",
              "/api/camera.png", "/api/stream"):
        assert p in paths
    page = client.get("/")
    assert page.status_code == 200 and "dashboard.js" in page.text and "<iframe" in page.text
    for asset in ("dashboard.js", "dashboard.css"):
        assert client.get(f"/static/{asset}").status_code == 200
    assert "http" not in "".join(line for line in page.text.splitlines() if "src=" in line and "iframe" not in line)


def test_status_answers_fast_while_training(client):
    client.put("/api/settings", json={"fields": 256})
    client.post("/api/control/start")
    time.sleep(0.3)
    lat = []
    for _ in range(40):
        t0 = time.perf_counter()
        assert client.get("/api/status").status_code == 200
        lat.append(time.perf_counter() - t0)
        time.sleep(0.01)
    assert status(client)["run_state"] == "running"
    assert sorted(lat)[int(0.95 * len(lat))] < 0.1  # the benchmark measures the real server (p95 < 50 ms)


@pytest.mark.parametrize("flag", ["--port", "--viser-port"])
def test_serve_refuses_a_busy_port(flag):
    import socket
    import subprocess
    import sys
    from pathlib import Path

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        busy = str(s.getsockname()[1])
        other = "--viser-port" if flag == "--port" else "--port"
        res = subprocess.run([sys.executable, "-m", "app.cli", "serve", flag, busy, other, "0", "--paused"],
                             cwd=Path(__file__).resolve().parents[1], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert f"127.0.0.1:{busy} is not available" in res.stderr and flag in res.stderr
